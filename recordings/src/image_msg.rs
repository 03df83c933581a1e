//! Image messages of MCAP recordings → OpenCV images: Foxglove's
//! `RawImage`/`CompressedImage` (protobuf) and ROS 2's
//! `sensor_msgs/msg/Image`/`CompressedImage` (CDR); and the JPEG message
//! every writer of `/camera/image` sends.

use foxglove::Decode;
use opencv::core::{Mat, Vector, CV_8UC1, CV_8UC3};
use opencv::prelude::*;
use serde::Deserialize;

use crate::error::{RecordingError, Result};
pub use pendulum_vision::gray::to_gray;

/// Schema names recognised as images.
pub const IMAGE_SCHEMAS: [&str; 4] = ["foxglove.RawImage", "foxglove.CompressedImage", "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"];

fn bad(m: impl Into<String>) -> RecordingError {
    RecordingError::Image(m.into())
}

/// A Foxglove timestamp from nanoseconds (seconds saturate at u32::MAX,
/// the year 2106).
pub fn timestamp(t_ns: u64) -> foxglove::messages::Timestamp {
    foxglove::messages::Timestamp::new((t_ns / 1_000_000_000).min(u32::MAX as u64) as u32, (t_ns % 1_000_000_000) as u32)
}

/// The `foxglove.CompressedImage` of a JPEG, its header stamped `t_ns`.
pub fn jpeg_message(t_ns: u64, jpeg: Vec<u8>) -> foxglove::messages::CompressedImage {
    foxglove::messages::CompressedImage { timestamp: Some(timestamp(t_ns)), frame_id: "camera".into(), data: jpeg.into(), format: "jpeg".into() }
}

/// The `foxglove.RawImage` of 8-bit grey pixels, row after row, its header
/// stamped `t_ns`.
pub fn mono8_message(t_ns: u64, pixels: Vec<u8>, width: u32, height: u32) -> foxglove::messages::RawImage {
    foxglove::messages::RawImage { timestamp: Some(timestamp(t_ns)), frame_id: "camera".into(), width, height, encoding: "mono8".into(), step: width, data: pixels.into() }
}

/// A Mat over raw pixel rows with a given stride, converted to grey or BGR.
fn raw_to_mat(width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> Result<Mat> {
    let (channels, typ) = match encoding {
        "mono8" | "8UC1" => (1usize, CV_8UC1),
        "bgr8" | "rgb8" | "8UC3" => (3, CV_8UC3),
        e => return Err(bad(format!("image encoding `{e}` is not supported (mono8, rgb8, bgr8)"))),
    };
    let (w, h, step) = (width as usize, height as usize, step as usize);
    if w == 0 || h == 0 || w > i32::MAX as usize || h > i32::MAX as usize || step < w * channels || (data.len() as u128) < step as u128 * (h as u128 - 1) + (w * channels) as u128 {
        return Err(bad(format!("image message too short: {}x{} step {step}, {} bytes", w, h, data.len())));
    }
    let mut m = Mat::new_rows_cols_with_default(h as i32, w as i32, typ, opencv::core::Scalar::all(0.0))?;
    let bytes = m.data_bytes_mut()?;
    for r in 0..h {
        bytes[r * w * channels..(r + 1) * w * channels].copy_from_slice(&data[r * step..r * step + w * channels]);
    }
    if encoding == "rgb8" {
        let mut bgr = Mat::default();
        opencv::imgproc::cvt_color_def(&m, &mut bgr, opencv::imgproc::COLOR_RGB2BGR)?;
        return Ok(bgr);
    }
    Ok(m)
}

fn decode_compressed(data: &[u8]) -> Result<Mat> {
    let buf = Vector::<u8>::from_slice(data);
    let m = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_UNCHANGED)?;
    if m.empty() {
        return Err(bad("compressed image does not decode"));
    }
    Ok(m)
}

#[derive(Deserialize)]
#[allow(dead_code)]
struct RosTime {
    sec: i32,
    nanosec: u32,
}

#[derive(Deserialize)]
#[allow(dead_code)]
struct RosHeader {
    stamp: RosTime,
    frame_id: String,
}

/// `sensor_msgs/msg/Image`.
#[derive(Deserialize)]
#[allow(dead_code)]
struct RosImage {
    header: RosHeader,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Deserialize)]
#[allow(dead_code)]
struct RosCompressed {
    header: RosHeader,
    format: String,
    data: Vec<u8>,
}

/// A decoded image and the timestamp its message carries (ns), if any.
pub struct DecodedImage {
    /// Grey (CV_8UC1) or BGR (CV_8UC3).
    pub mat: Mat,
    /// Header stamp in ns, when the message has one.
    pub stamp_ns: Option<u64>,
}

/// Decodes an image message of schema `schema`.
pub fn decode(schema: &str, data: &[u8]) -> Result<DecodedImage> {
    match schema {
        "foxglove.RawImage" => {
            let m = foxglove::messages::RawImage::decode(data).map_err(|e| bad(format!("RawImage: {e}")))?;
            let stamp_ns = m.timestamp.map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64);
            Ok(DecodedImage { mat: raw_to_mat(m.width, m.height, &m.encoding, m.step, &m.data)?, stamp_ns })
        }
        "foxglove.CompressedImage" => {
            let m = foxglove::messages::CompressedImage::decode(data).map_err(|e| bad(format!("CompressedImage: {e}")))?;
            let stamp_ns = m.timestamp.map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64);
            Ok(DecodedImage { mat: decode_compressed(&m.data)?, stamp_ns })
        }
        "sensor_msgs/msg/Image" => {
            let m: RosImage = cdr::deserialize(data).map_err(|e| bad(format!("sensor_msgs/msg/Image CDR: {e}")))?;
            let stamp_ns = Some(m.header.stamp.sec.max(0) as u64 * 1_000_000_000 + m.header.stamp.nanosec as u64);
            Ok(DecodedImage { mat: raw_to_mat(m.width, m.height, &m.encoding, m.step, &m.data)?, stamp_ns })
        }
        "sensor_msgs/msg/CompressedImage" => {
            let m: RosCompressed = cdr::deserialize(data).map_err(|e| bad(format!("sensor_msgs/msg/CompressedImage CDR: {e}")))?;
            let stamp_ns = Some(m.header.stamp.sec.max(0) as u64 * 1_000_000_000 + m.header.stamp.nanosec as u64);
            Ok(DecodedImage { mat: decode_compressed(&m.data)?, stamp_ns })
        }
        s => Err(bad(format!("schema `{s}` is not an image"))),
    }
}
