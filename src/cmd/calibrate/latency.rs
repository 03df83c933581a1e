//! `calibrate latency`: the camera's delay from a recording of the cart
//! moving, its cart tags' x against the encoder's.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_calib::latency::LatencyInputs;

use crate::io::write_output;

/// The latency its frames were stamped with, the encoder's (t, x), and the
/// camera's cart x at each frame's stamp, from a `live --mcap` recording.
fn latency_inputs(rec: &Path, rig: &pendulum_vision::rig::Rig) -> Result<LatencyInputs> {
    use pendulum_recordings::dataset::RIG_ATTACHMENT;
    use pendulum_recordings::mcap_stream::{McapItem, McapStream};
    use pendulum_recordings::messages::{decode, Encoder, JsonMessage, IMAGE_TOPIC};
    let mut stream = McapStream::open(rec)?;
    let mut stamped_ms = None;
    let mut encoder = Vec::new();
    while let Some(item) = stream.next_item() {
        match item? {
            McapItem::Attachment { name, data, .. } if name == RIG_ATTACHMENT => {
                let text = String::from_utf8(data).map_err(|_| anyhow::anyhow!("{}: the rig.toml attachment is not UTF-8", rec.display()))?;
                stamped_ms = Some(pendulum_vision::rig::Rig::from_toml(&text, rec)?.camera.latency_ms);
            }
            McapItem::Message { channel, log_time_ns, data } if channel.topic == Encoder::TOPIC.topic => {
                let e: Encoder = decode(rec, log_time_ns, &data)?;
                if e.t.is_finite() && e.x.is_finite() {
                    encoder.push((e.t, e.x));
                }
            }
            _ => {}
        }
    }
    let stamped_ms = stamped_ms.with_context(|| format!("{}: no rig.toml attachment, so the latency its frames were stamped with is unknown (record it with `pendulum live --mcap`)", rec.display()))?;
    if encoder.is_empty() {
        bail!("{}: no /cart/encoder messages: the recording needs the cart's encoder (record with a cart that has one)", rec.display());
    }
    if rig.cart_tags.is_empty() {
        bail!("the rig has no cart tags: the camera cannot see the cart's x to time it against the encoder");
    }
    encoder.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut src = pendulum_recordings::open(&rec.to_string_lossy(), None, Some(IMAGE_TOPIC))?;
    let mut det = pendulum_vision::detect::Detector::new(pendulum_vision::detect::DetectorConfig::default())?;
    let ids: Vec<u32> = rig.cart_tags.iter().map(|t| t.id).collect();
    let mut camera = Vec::new();
    let mut frames = 0;
    let bar = crate::progress::bar(src.len_hint().unwrap_or(0) as u64, "finding the cart tags");
    while let Some(f) = src.next_frame() {
        let f = f?;
        frames += 1;
        let dets = pendulum_vision::detect::filter_detections(det.detect(&f.gray, None)?, &ids);
        if let Some(x) = pendulum_calib::pivot::cart_x(rig, &dets) {
            camera.push((f.t_s, x));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(LatencyInputs { stamped_ms, encoder, camera, frames })
}

pub(super) fn latency(rec: &Path, rig_path: Option<&Path>, output: &Path) -> Result<()> {
    let mut inputs = vec![("RECORDING", rec)];
    inputs.extend(rig_path.map(|p| ("--rig", p)));
    crate::io::refuse_overwrite(&inputs, &[("-o", output)])?;
    crate::io::check_output_dir(output)?;
    let (rig, _) = super::super::rig_for_input(rig_path, &rec.to_string_lossy())?;
    let inputs = latency_inputs(rec, &rig)?;
    // what the fit rests on: the cart's x in the frames (a new latency
    // changes no fit, so tracking again would check nothing)
    let share = inputs.tracked_share();
    let LatencyInputs { stamped_ms, encoder, camera, frames } = inputs;
    if share < super::super::verify::MIN_TRACKED {
        bail!(
            "{}: the cart's tags give its x in {} of the {frames} frames ({:.1} %, {:.0} % needed): the camera must see the cart over its whole travel; record it again (docs/guide.md, \"The latency\")",
            rec.display(),
            camera.len(),
            100.0 * share,
            100.0 * super::super::verify::MIN_TRACKED
        );
    }
    println!("check: the cart's tags give its x in {} of the {frames} frames of {} ({:.1} %)", camera.len(), rec.display(), 100.0 * share);
    let fit = pendulum_calib::latency::fit_latency(&camera, &encoder, &pendulum_calib::latency::LatencySearch::default()).map_err(|e| anyhow::anyhow!("{}: {e}", rec.display()))?;
    let latency_ms = stamped_ms + fit.shift_s * 1e3;
    if !(latency_ms >= 0.0) {
        bail!("{}: the fit puts the camera {:.1} ms ahead of the encoder, which no camera is: check the encoder's timestamps", rec.display(), -latency_ms);
    }
    let mut out = rig.clone();
    out.camera.latency_ms = (latency_ms * 100.0).round() / 100.0;
    write_output(output, out.to_toml().as_bytes())?;
    println!(
        "camera latency {:.2} ms (frames were stamped with {:.2} ms; shift {:+.2} ms), from {} frames against {} encoder readings; residual {:.2} mm RMS, cart motion {:.1} mm RMS; wrote {}",
        out.camera.latency_ms,
        stamped_ms,
        fit.shift_s * 1e3,
        fit.samples,
        encoder.len(),
        fit.residual_rms_m * 1e3,
        fit.motion_std_m * 1e3,
        output.display()
    );
    Ok(())
}
