//! `live --camera`'s value, parsed and checked with the command line: the
//! simulated rig, a V4L2 device, or a GStreamer pipeline.

/// What `--camera` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSpec {
    /// `sim`: the simulated rig rendered in real time.
    Sim,
    /// A V4L2 device: its index (`0`) or its path (`/dev/video0`, a
    /// `/dev/v4l/by-id/…` link).
    Device(String),
    /// A GStreamer pipeline (anything with `!`), ending in an appsink.
    Pipeline(String),
}

impl std::str::FromStr for CameraSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let t = text.trim();
        if t.is_empty() {
            return Err("empty: give a device index (0), a device path (/dev/video0), a GStreamer pipeline, or sim".into());
        }
        if t == "sim" {
            return Ok(Self::Sim);
        }
        if t.contains('!') {
            if t.split('!').any(|element| element.trim().is_empty()) {
                return Err(format!("`{t}`: a GStreamer pipeline with an empty element (`! !`, or `!` at an end)"));
            }
            return Ok(Self::Pipeline(t.to_string()));
        }
        if t.parse::<u32>().is_ok() || t.starts_with("/dev/") {
            return Ok(Self::Device(t.to_string()));
        }
        Err(format!(
            "`{t}` is not a camera: give a device index (0), a device path (/dev/video0), a GStreamer pipeline (with `!`), or sim; a recorded video plays through a pipeline (`filesrc location={t} ! decodebin ! videoconvert ! video/x-raw,format=BGR ! appsink sync=true`), or `pendulum track` reads it"
        ))
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sim => f.write_str("sim"),
            Self::Device(d) | Self::Pipeline(d) => f.write_str(d),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::CameraSpec;

    #[test]
    fn devices_pipelines_and_sim_parse_and_anything_else_is_refused() {
        let p = |s: &str| s.parse::<CameraSpec>();
        assert_eq!(p("sim"), Ok(CameraSpec::Sim));
        assert_eq!(p("0"), Ok(CameraSpec::Device("0".into())));
        assert_eq!(p("/dev/video2"), Ok(CameraSpec::Device("/dev/video2".into())));
        let gst = "videotestsrc ! videoconvert ! appsink";
        assert_eq!(p(gst), Ok(CameraSpec::Pipeline(gst.into())));
        assert_eq!(p(gst).unwrap().to_string(), gst);
        for bad in ["", "  ", "clip.mp4", "videotestsrc ! ! appsink", "videotestsrc !", "-1"] {
            assert!(p(bad).is_err(), "{bad:?} was accepted");
        }
        assert!(p("clip.mp4").unwrap_err().contains("filesrc location=clip.mp4"));
    }
}
