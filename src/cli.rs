//! Command-line interface (interfaces.md §3).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// A camera becomes the angle sensor of an inverted pendulum on a cart.
#[derive(Debug, Parser)]
#[command(name = "pendulum", version, about, propagate_version = true)]
pub struct Cli {
    /// More log output (-v info, -vv debug); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the linearised model's parameters, poles and zeros.
    Model(ModelArgs),
    /// Simulate the cart-pole, open or closed loop.
    Sim(SimArgs),
    /// Design the controllers' gains for a plant (a rig's or params file's
    /// [plant]) by the paper preset's pole placement; write them to [gains].
    Tune(TuneArgs),
    /// The main job: the fuzzy-PID balancing the paper cart-pole through a webcam-like
    /// camera (40 ms latency, 5 % of frames lost), written to out/.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        #[command(flatten)]
        plant: PlantArgs,
    },
    /// Camera fps against transfer delay for each controller, with the camera in the loop.
    Sweep(SweepArgs),
    /// Compare PD, PID, fuzzy and both fuzzy-PIDs on the same runs (a Markdown table),
    /// on the full plant or the paper's Θ(s)/F(s).
    Compare(CompareArgs),
    /// Track the pendulum in a video, image sequence or MCAP recording.
    Track(TrackArgs),
    /// Measure the tracker against ground truth on datasets.
    Eval(EvalArgs),
    /// Balance a cart from a live camera or a GStreamer pipeline, or the simulated rig in real time.
    Live(LiveArgs),
    /// Calibrate the camera (intrinsics), the rig (extrinsics), the pivot and zero angle, or the camera's latency.
    #[command(subcommand)]
    Calibrate(CalibrateCommand),
    /// Generate, export and preview synthetic datasets with ground truth.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Evaluate, plot or export fuzzy engines (.fll or .fis).
    #[command(subcommand)]
    Fuzzy(FuzzyCommand),
    /// Build a rig: print its tags and a calibration board at true scale, or write a rig file from measurements.
    #[command(subcommand)]
    Rig(RigCommand),
}

#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// The rig's tags (each rod tag on a patch of the rod's face, with cut
    /// and fold marks), a 100 mm scale bar, and with --board the calibration
    /// board, at true scale, as PDF or SVG.
    Print {
        /// The rig file.
        rig: PathBuf,
        /// TAGS.pdf or TAGS.svg.
        #[arg(short, long)]
        output: PathBuf,
        /// Also the calibration board on a page of its own: chess:COLSxROWS:SQUARE_M (inner corners) or aprilgrid:COLSxROWS:TAG_M:GAP_M.
        #[arg(long)]
        board: Option<String>,
        /// a4 or letter.
        #[arg(long, default_value = "a4")]
        paper: String,
    },
    /// A commented rig.toml from a few measurements; every key a
    /// calibration refines later is marked so.
    Init {
        /// The rig file to write.
        #[arg(short, long)]
        output: PathBuf,
        /// The rod's length from the pivot, m.
        #[arg(long, allow_negative_numbers = true)]
        rod_length: f64,
        /// The rod's face width, m (a tag and its white border must fit across it).
        #[arg(long, allow_negative_numbers = true)]
        rod_width: f64,
        /// The rod's thickness, m.
        #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
        rod_thickness: f64,
        /// A rod tag as ID:SIZE:S (its black square, and its centre's distance from the pivot along the rod, m); repeat for each.
        #[arg(long = "tag", required = true)]
        tags: Vec<String>,
        /// A cart tag as ID:SIZE:DX:DY:DZ (its centre from the pivot along X, toward the camera, and up Z, m); repeat for each.
        #[arg(long = "cart-tag")]
        cart_tags: Vec<String>,
        /// How far in front of the pivot the camera stands, m.
        #[arg(long, allow_negative_numbers = true)]
        camera_distance: f64,
        /// How far above the pivot the camera stands, m (below: negative).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        camera_height: f64,
        /// The camera's image, WIDTHxHEIGHT px.
        #[arg(long, default_value = "640x480")]
        image: String,
        /// The lens's horizontal field of view, degrees (a guess until `calibrate camera`).
        #[arg(long, default_value_t = 70.0, allow_negative_numbers = true)]
        hfov_deg: f64,
    },
}

#[derive(Debug, Subcommand)]
pub enum FuzzyCommand {
    /// Evaluate an engine on a CSV of inputs.
    Eval {
        /// Engine file (.fll or .fis).
        engine: PathBuf,
        /// CSV whose header names the engine's inputs, in any order.
        #[arg(long, value_name = "IN.csv")]
        inputs: PathBuf,
        /// Output: the input columns, then one column per output variable.
        #[arg(long, value_name = "OUT.csv")]
        csv: PathBuf,
    },
    /// Draw every variable's terms, and the control surface of a 2-input engine.
    Plot {
        /// Engine file (.fll or .fis).
        engine: PathBuf,
        /// Output image (.svg or .png).
        #[arg(short, long, value_name = "FILE.svg")]
        output: PathBuf,
        /// Which output variable the surface shows (default the first).
        #[arg(long, value_name = "NAME")]
        surface_output: Option<String>,
    },
    /// Write an engine (e.g. one imported from FIS) as FLL.
    Export {
        /// Engine file (.fll or .fis).
        engine: PathBuf,
        /// Output .fll file.
        #[arg(short, long, value_name = "OUT.fll")]
        output: PathBuf,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    Paper,
    Ctms,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Ctms => "ctms",
        }
    }
}

#[derive(Debug, Args)]
pub struct PlantArgs {
    /// Built-in parameter set.
    #[arg(long, value_enum, default_value = "paper")]
    pub preset: Preset,
    /// Your rig's parameters: a TOML file with M, m, b, I, l, g (and optional
    /// pivot_friction, track_half_length). Overrides --preset.
    #[arg(long, value_name = "FILE.toml")]
    pub params: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ModelArgs {
    #[command(flatten)]
    pub plant: PlantArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TuneArgs {
    /// A rig with a [plant] table, or a params file.
    #[arg(value_name = "FILE.toml")]
    pub file: PathBuf,
    /// Output: the same file with its [gains] table (re)written.
    #[arg(short, long, value_name = "OUT.toml")]
    pub output: PathBuf,
    /// The four closed-loop poles, s⁻¹ (default the paper preset's
    /// -8,-12,-0.3,-1: two fast for the angle, two slow for the cart).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_name = "P1,P2,P3,P4")]
    pub poles: Vec<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerKind {
    /// Force 0: the uncontrolled nonlinear plant.
    None,
    /// PD on θ with the cart-recentring outer loop.
    Pd,
    /// PID on θ with the cart-recentring outer loop.
    Pid,
    /// The paper's Mamdani controller (angle, angular velocity → force).
    Fuzzy,
    /// Fuzzy self-tuning PD (angle error, rate → Kp, Kd).
    FuzzyPid,
    /// The paper's fuzzy self-tuning PD: the angle error alone → Kp, Kd.
    FuzzyPidPaper,
}

impl ControllerKind {
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::None => "none",
            ControllerKind::Pd => "pd",
            ControllerKind::Pid => "pid",
            ControllerKind::Fuzzy => "fuzzy",
            ControllerKind::FuzzyPid => "fuzzy-pid",
            ControllerKind::FuzzyPidPaper => "fuzzy-pid-paper",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CompareModel {
    /// The nonlinear cart-pole with its position loop.
    Full,
    /// The paper's linear Θ(s)/F(s).
    Tf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SensorKind {
    /// Exact θ, ω, x, v.
    Ideal,
    /// HiTechnic NXT angle sensor: 1° steps, offset, its own sample rate.
    AngleSensor,
    /// The camera: rendered frames, tracked causally, latency-compensated.
    Vision,
}

impl SensorKind {
    pub fn name(self) -> &'static str {
        match self {
            SensorKind::Ideal => "ideal",
            SensorKind::AngleSensor => "angle-sensor",
            SensorKind::Vision => "vision",
        }
    }
}

#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub plant: PlantArgs,
    /// Balancing controller.
    #[arg(long, value_enum, default_value = "pd")]
    pub controller: ControllerKind,
    /// What the controller measures.
    #[arg(long, value_enum, default_value = "ideal")]
    pub sensor: SensorKind,
    /// Simulated time, s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Initial angle, rad (0.0873 rad = 5°).
    #[arg(long, default_value_t = 0.0873, allow_negative_numbers = true)]
    pub theta0: f64,
    /// A disturbance, repeatable: `impulse:N_S@T` (N·s at T s) or `step:N@T`.
    #[arg(long, value_name = "KIND:VALUE@T")]
    pub disturbance: Vec<String>,
    /// Controller rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Physics (RK4) step, s.
    #[arg(long, default_value_t = 1e-3)]
    pub dt: f64,
    /// Camera frame rate for --sensor vision, Hz.
    #[arg(long, default_value_t = 60.0)]
    pub camera_fps: f64,
    /// Camera exposure, ms.
    #[arg(long, default_value_t = 2.0)]
    pub exposure_ms: f64,
    /// Camera readout and transfer after the exposure, ms (the loop's latency
    /// is half the exposure plus this).
    #[arg(long, default_value_t = 8.0)]
    pub transfer_ms: f64,
    /// --sensor vision: a rolling shutter's readout, top row to bottom, ms (0: a
    /// global shutter). The frame leaves --transfer-ms after its last row; the
    /// tracker's rig says the readout.
    #[arg(long, default_value_t = 0.0)]
    pub readout_ms: f64,
    /// Fraction of camera frames dropped, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// --sensor vision: the camera alone, without the cart's motor encoder
    /// (by default the encoder's x, in 0.49 mm NXT counts, is read every tick too).
    #[arg(long)]
    pub no_encoder: bool,
    /// --sensor vision: the encoder's wheel slips from START s for DURATION s,
    /// counting FACTOR of the cart's travel (`1:2:0.5`: half, from 1 s to 3 s).
    /// The observer should drop the encoder and take it back; the JSON's
    /// `faults` says when.
    #[arg(long, value_name = "START:DURATION:FACTOR")]
    pub encoder_slip: Option<String>,
    /// --sensor vision: one count of the cart's encoder, mm (the NXT's
    /// 360 counts a turn on 28 mm wheels: 0.4887).
    #[arg(long, default_value_t = 1e3 * pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT)]
    pub encoder_step_mm: f64,
    /// The observer's innovation gate, in standard deviations (`inf`: fuse
    /// every reading, and never drop a sensor).
    #[arg(long, default_value_t = pendulum_control::observer::DEFAULT_GATE_SIGMA)]
    pub gate_sigma: f64,
    /// The force the cart gets per force commanded (0.82: a 7.4 V battery
    /// the motor model takes for 9 V). The observer is not told.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub actuator_gain: f64,
    /// Drive the cart through its motors (the `--params` file's or rig's
    /// motor keys, else the NXT pair's) on a battery of this many volts, as
    /// live's NXT and EV3 drivers do: each force a whole
    /// percent of the battery, with the back-EMF at the observer's velocity
    /// added, and the motors deliver what that gives at the cart's true
    /// velocity (times `--actuator-gain`). Default: the force itself.
    #[arg(long, value_name = "VOLTS", allow_negative_numbers = true)]
    pub battery: Option<f64>,
    /// With `--battery`: the battery's internal resistance, Ω (0 to 5). It
    /// sags as the motors pull; the driver, as live's, knows only the
    /// voltage (six tired alkaline cells: 2 Ω or more; LEGO's rechargeable
    /// pack: a few tenths).
    #[arg(long, value_name = "OHMS", allow_negative_numbers = true, requires = "battery")]
    pub battery_ohm: Option<f64>,
    /// Let the observer learn the actuator gain, with this random walk (1/s;
    /// try 0.001). 0 holds it at 1.
    #[arg(long, default_value_t = 0.0)]
    pub gain_walk: f64,
    /// Add a pseudo-random ±N force to every command, and let `--gain-walk`
    /// learn the gain from it alone: a force the loop does not shape, so the
    /// gain learnt while balancing is not biased by the loop (0: off).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub dither: f64,
    /// How long each `--dither` value is held, ms.
    #[arg(long, default_value_t = 1e3 * pendulum_control::step::DEFAULT_DITHER_HOLD_S, allow_negative_numbers = true)]
    pub dither_hold_ms: f64,
    /// The random walk of the encoder's offset to the camera's x, m²/s: how
    /// fast the observer lets the offset follow the camera's cart x (0: one
    /// constant offset, settled early and then fixed).
    #[arg(long, default_value_t = pendulum_control::observer::DEFAULT_ENCODER_WALK_M2_S, allow_negative_numbers = true)]
    pub encoder_walk: f64,
    /// From each command to its force acting on the cart, ms (a link's
    /// one-way delay, as `nxt:sim?delay_ms=` gives a simulated brick); the
    /// observer is told it, as `live --actuator-delay-ms` tells it.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub command_delay_ms: f64,
    /// Seed of the camera's noise and drops.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Angle-sensor mounting offset, degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub sensor_offset_deg: f64,
    /// Engine for --controller fuzzy or fuzzy-pid (.fll or .fis) instead of
    /// the shipped one; its inputs and outputs must match the controller's.
    #[arg(long, value_name = "ENGINE.fll")]
    pub engine: Option<PathBuf>,
    /// Disable the outer loop that keeps the cart near the track centre.
    #[arg(long)]
    pub no_position_loop: bool,
    /// The observer's unmodelled-force noise density, N²·s: larger follows
    /// pushes faster, smaller filters the measurement noise harder.
    #[arg(long, default_value_t = pendulum_control::observer::DEFAULT_FORCE_NOISE_N2_S, allow_negative_numbers = true)]
    pub force_noise: f64,
    /// Write the trajectory: t,theta,omega,x,v,force, one row per control step.
    #[arg(long, value_name = "TRAJ.csv")]
    pub csv: Option<PathBuf>,
    /// Write the run summary as JSON.
    #[arg(long, value_name = "SUMMARY.json")]
    pub json: Option<PathBuf>,
    /// Write an MCAP recording (truth, sensor, estimate, command topics).
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    /// Plot θ, x and the force over time (.svg or .png).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub plant: PlantArgs,
    /// What the controllers measure.
    #[arg(long, value_enum, default_value = "ideal")]
    pub sensor: SensorKind,
    /// Initial angle of the first run, rad.
    #[arg(long, default_value_t = 0.0873)]
    pub theta0: f64,
    /// Impulse of the second run, N·s, applied at 1 s from upright.
    #[arg(long, default_value_t = 0.5)]
    pub impulse: f64,
    /// Length of each run, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Bisection steps of the largest-impulse search (each halves a 20 N·s bracket).
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u32).range(0..=30))]
    pub robustness_steps: u32,
    /// The plant: the full nonlinear cart-pole, or `tf`, the paper's analysis
    /// (the linear Θ(s)/F(s) alone, ideal sensor, no position loop).
    #[arg(long = "plant", value_name = "PLANT", value_enum, default_value = "full")]
    pub model: CompareModel,
    /// --sensor vision: transfer after the exposure, ms (latency = 1 ms + this).
    #[arg(long, default_value_t = 8.0)]
    pub transfer_ms: f64,
    /// --sensor vision: fraction of frames lost, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Print JSON instead of a Markdown table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Render a dataset (MCAP with images, truth and sensor streams).
    Generate {
        /// clean, blur, noisy, lowlight, oblique, far, occlusion, stress or fast.
        #[arg(long)]
        preset: String,
        /// Seed: the output is a function of (preset, seed, frames).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of frames.
        #[arg(long, default_value_t = 600)]
        frames: usize,
        /// Override the preset's motion: random, chirp, steps, balance,
        /// freefall (let go from upright: a swing for calibrate pivot) or
        /// hang (at rest: the zero angle for calibrate pivot --rest).
        #[arg(long)]
        motion: Option<String>,
        /// Override the preset's frame rate, Hz.
        #[arg(long)]
        fps: Option<f64>,
        /// Override the preset's exposure time, ms (0: no motion blur; at most
        /// one frame period).
        #[arg(long, value_name = "MS", allow_negative_numbers = true)]
        exposure_ms: Option<f64>,
        /// Render this rig (camera, rod, rod and cart tags) instead of the preset's;
        /// the preset keeps its motion and camera effects.
        #[arg(long, value_name = "RIG.toml")]
        rig: Option<PathBuf>,
        /// Output .mcap file.
        #[arg(short, long, value_name = "OUT.mcap")]
        output: PathBuf,
    },
    /// Write a dataset's frames as a video or image sequence, with gt.csv and rig.toml.
    Export {
        /// Dataset .mcap file.
        dataset: PathBuf,
        /// OUT.mkv (FFV1, lossless), OUT.avi (MJPG, lossy), OUT.mp4 (mp4v, lossy)
        /// or an image-sequence pattern such as DIR/frames/%05d.png.
        #[arg(long, value_name = "OUT")]
        video: PathBuf,
    },
    /// Draw a contact sheet of frames with their true angles.
    Preview {
        /// Dataset .mcap file.
        dataset: PathBuf,
        /// Output image (.png or .jpg).
        #[arg(short, long, value_name = "sheet.png")]
        output: PathBuf,
        /// Number of frames on the sheet.
        #[arg(long, default_value_t = 12)]
        count: usize,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The AprilTag C library.
    Apriltag,
    /// OpenCV's aruco module (DICT_APRILTAG_36h11, CORNER_REFINE_APRILTAG).
    Aruco,
}

#[derive(Debug, Args, Clone)]
pub struct TrackerArgs {
    /// Tag detector (it finds the tags; edge tracking follows them from frame to frame
    /// unless --no-edge-tracking).
    #[arg(long, value_enum, default_value = "apriltag")]
    pub backend: BackendArg,
    /// AprilTag quad_decimate (1 = full resolution).
    #[arg(long, default_value_t = 1.0)]
    pub decimate: f32,
    /// AprilTag quad_sigma (blur before quad detection, px).
    #[arg(long, default_value_t = 0.0)]
    pub sigma: f32,
    /// Disable AprilTag's edge refinement.
    #[arg(long)]
    pub no_refine_edges: bool,
    /// AprilTag worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: u8,
    /// Search the full frame every time (no region-of-interest tracking).
    #[arg(long)]
    pub no_roi: bool,
    /// Causal estimates only (what live mode produces), no smoothing.
    #[arg(long)]
    pub causal: bool,
    /// Never undo motion blur: by default a rod tag the crops miss is looked for again
    /// with the blur its predicted motion over the exposure (the rig's `exposure_ms`,
    /// a dataset's own) gives undone.
    #[arg(long)]
    pub no_deblur: bool,
    /// Run the detector on every frame: by default, while every rod tag was found on the
    /// last frame, the tags are followed from their predicted edges and checked against
    /// their bitmaps, and the detector runs only when a check fails.
    #[arg(long)]
    pub no_edge_tracking: bool,
    /// θ process noise density of the smoother's Kalman filter (rad²/s⁷ for cj, rad²/s⁵ for ca,
    /// rad²/s³ for cv; defaults 1e4, 100 and 0.05).
    #[arg(long, allow_negative_numbers = true)]
    pub q_theta: Option<f64>,
    /// Motion model of the smoother's Kalman filter (the causal filter is cv); cj runs with
    /// ca beside it, the two averaged by their likelihoods, ca and cv run alone.
    #[arg(long, value_enum, default_value = "cj")]
    pub model: ModelArg,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// Constant velocity.
    Cv,
    /// Constant acceleration.
    Ca,
    /// Constant jerk.
    Cj,
}

#[derive(Debug, Args)]
pub struct TrackArgs {
    /// Video file, image-sequence pattern (frames/%05d.png), .mcap or .db3 file, or rosbag2 folder.
    pub video: String,
    /// Rig file (default for an MCAP input: its `rig.toml` attachment, which
    /// datasets and `live --mcap` recordings carry).
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,
    /// Output CSV: frame,t,theta,omega,x,valid (+ theta_std,rms_px,tags,full_frame).
    #[arg(long, value_name = "OUT.csv")]
    pub csv: PathBuf,
    /// Also write /pendulum/estimate to an MCAP file.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    /// Write a video with the tags, the fitted rod and the angle drawn.
    #[arg(long, value_name = "OUT.mkv")]
    pub annotate: Option<PathBuf>,
    /// Frame rate for inputs without timestamps, such as image sequences (default: the container's, else 60).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Exposure time, ms: t = stamp + exposure/2 [default: the rig's exposure_ms for video files and
    /// image sequences, whose stamps mark the exposure start; 0 for recordings' header stamps].
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    /// Image topic of an MCAP file or ROS 2 bag (default: the first image topic).
    #[arg(long)]
    pub topic: Option<String>,
    #[command(flatten)]
    pub tracker: TrackerArgs,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Dataset .mcap files, folders of them, or folders `dataset export` wrote (a video or frames/, gt.csv, rig.toml).
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Frame rate of exported image sequences (default 60).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Use this rig instead of each dataset's true rig; the true rig runs
    /// beside it and both θ errors are reported (what calibration costs).
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Plot θ error over time for each dataset (.svg or .png).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Also fit each rod tag alone, the pivot's x held at the truth, and
    /// report its θ error at rest (|ω| < 100°/s) and swinging fast (|ω| ≥
    /// 300°/s): what each tag says, and which one a bias comes from.
    #[arg(long)]
    pub per_tag: bool,
    #[command(flatten)]
    pub tracker: TrackerArgs,
}

#[derive(Debug, Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub plant: PlantArgs,
    /// Camera frame rates, Hz.
    #[arg(long, value_delimiter = ',', default_value = "30,60,120,240")]
    pub fps: Vec<f64>,
    /// Transfer after the exposure, ms (what `sim` calls --transfer-ms; the
    /// latency is half the exposure plus this).
    #[arg(long, alias = "latency-ms", value_delimiter = ',', default_value = "0,20,40,60,80,100")]
    pub transfer_ms: Vec<f64>,
    /// Fraction of frames lost, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Length of each run, s (a 0.5 N·s impulse comes half-way).
    #[arg(long, default_value_t = 8.0)]
    pub duration: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct LiveArgs {
    /// V4L2 device index or path, a GStreamer pipeline (anything with `!`),
    /// or `sim`: the simulated rig rendered in real time (needs --cart sim).
    #[arg(long, value_name = "DEVICE_OR_PIPELINE")]
    pub camera: crate::camera::CameraSpec,
    /// Rig file (optional with --camera sim: the built-in rig).
    #[arg(long, value_name = "RIG.toml")]
    pub rig: Option<PathBuf>,
    /// The plant and drive: a params file or a rig with a [plant] table.
    /// Default: the rig's [plant], else the paper's (with a warning).
    #[arg(long, value_name = "FILE.toml")]
    pub params: Option<PathBuf>,
    /// sim, nxt:/dev/rfcomm0[?motors=AB&angle=1|none&stop=brake|coast&poll_ms=10],
    /// nxt:usb[?serial=…&…] (libusb), nxt:sim[?link=instant|bluetooth|bursts&battery=V&battery_ohm=R&…] (with --camera sim),
    /// ev3:[SYSFS_DIR][?ports=outA,outB&driver=lego-ev3-l-motor&stop=brake|coast] or serial:/dev/ttyUSB0.
    #[arg(long, default_value = "sim")]
    pub cart: crate::carts::CartSpec,
    /// Balancing controller; `none` records with the motors off and no
    /// limit stopping the run (a free swing, for `calibrate pivot` and
    /// `calibrate plant`), until --duration or Ctrl-C.
    #[arg(long, value_enum, default_value = "fuzzy-pid")]
    pub controller: ControllerKind,
    /// Engine for a fuzzy controller (.fll or .fis).
    #[arg(long, value_name = "ENGINE.fll")]
    pub engine: Option<PathBuf>,
    /// Record the camera frames, estimates, commands and the cart's encoder and angle-sensor readings to MCAP.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    /// Write one row per processed frame: source_frame,t,theta,omega,x,valid,force,latency_ms.
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// The camera's delay from mid-exposure to a frame's arrival, ms
    /// (default: the rig's `latency_ms`, which `calibrate latency` measures).
    #[arg(long, allow_negative_numbers = true)]
    pub latency_ms: Option<f64>,
    /// Delay from a command to the force acting on the cart, ms (the link and the motor driver).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub actuator_delay_ms: f64,
    /// Do not work out the camera-in-the-loop simulator's prediction for
    /// this plant, controller, camera and link before the motors start (2–3
    /// s of CPU once the cart has answered), nor refuse a setup it
    /// predicts to fall.
    #[arg(long)]
    pub no_predict: bool,
    /// Let the observer learn the actuator gain (force delivered per force
    /// commanded) with this random walk, 1/s (try 0.001); 0 holds it at 1.
    /// Learnt under `--excite`; biased while balancing unless `--dither`
    /// (see docs/results.md).
    #[arg(long, default_value_t = 0.0)]
    pub gain_walk: f64,
    /// Add a pseudo-random ±N force to every command, and let `--gain-walk`
    /// learn the gain from it alone: a force the loop does not shape, so the
    /// gain learnt while balancing is not biased by the loop (0: off).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub dither: f64,
    /// How long each `--dither` value is held, ms.
    #[arg(long, default_value_t = 1e3 * pendulum_control::step::DEFAULT_DITHER_HOLD_S, allow_negative_numbers = true)]
    pub dither_hold_ms: f64,
    /// Do not fuse the cart's encoder (its readings are still recorded): for
    /// wheels that slip, or frames the cart does not move (a replayed video).
    #[arg(long)]
    pub no_encoder: bool,
    /// Control rate when no frame arrives, Hz: a frame always triggers a tick, and the ticks between two frames are the fewest that keep this rate, evenly spaced.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Stop the motors beyond this |θ|, degrees.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub theta_limit_deg: f64,
    /// Stop the motors beyond this |x|, m.
    #[arg(long, default_value_t = 0.4, allow_negative_numbers = true)]
    pub track_limit_m: f64,
    /// Stop the motors after this long without an angle reading, ms.
    #[arg(long, default_value_t = 250.0, allow_negative_numbers = true)]
    pub watchdog_ms: f64,
    /// Frame rate for timestamps when the camera reports none.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Serve the live scene to the Foxglove app over WebSocket on 127.0.0.1.
    #[arg(long)]
    pub view: bool,
    /// Port of the --view server (0 picks a free one and prints it).
    #[arg(long, default_value_t = 8765)]
    pub view_port: u16,
    /// --camera sim: frame rate, Hz.
    #[arg(long, default_value_t = 60.0)]
    pub sim_fps: f64,
    /// --camera sim: exposure, ms.
    #[arg(long, default_value_t = 2.0)]
    pub sim_exposure_ms: f64,
    /// --camera sim: the camera's true latency, ms (default: the latency the loop assumes).
    #[arg(long, allow_negative_numbers = true)]
    pub sim_latency_ms: Option<f64>,
    /// --camera sim: fraction of frames lost, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub sim_drop_rate: f64,
    /// --camera sim: the camera stalls (delivers nothing more) this many seconds into the run (from the loop's first frame).
    #[arg(long)]
    pub sim_freeze_s: Option<f64>,
    /// --camera sim: the simulated rig's true plant and drive (a params file
    /// or a rig with [plant]); default the loop's own (--params or the
    /// rig's). A loop that assumes one plant while the cart is another.
    #[arg(long, value_name = "FILE.toml")]
    pub sim_params: Option<PathBuf>,
    /// --cart sim with --camera sim: the rod's angle when released, rad (π hangs).
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true)]
    pub sim_theta0: f64,
    /// --cart sim with --camera sim: a push, repeatable: `impulse:N_S@T` or `step:N@T` (T s into the run, from the loop's first frame).
    #[arg(long, value_name = "KIND:VALUE@T")]
    pub sim_disturbance: Vec<String>,
    /// --cart sim with --camera sim: a hand holds the rod still (only the cart moves).
    #[arg(long)]
    pub sim_hold_rod: bool,
    /// Instead of balancing, move the cart back and forth: x follows
    /// AMP_M·sin(2π·HZ·t), or a sum of tones AMP_M@HZ1+HZ2 (the rod held or
    /// hanging), a recording for `calibrate latency` and `calibrate plant`.
    /// Or `ramp[@N_PER_S]` (default 1 N/s): from rest, a force rising until
    /// the cart moves 20 mm, each way in turn, 2 s apart, for `calibrate
    /// plant --breakaway` (no dry friction compensated). Only the track
    /// limit and the watchdog stop it.
    #[arg(long, value_name = "AMP_M@HZ[+HZ]|ramp[@N_PER_S]")]
    pub excite: Option<String>,
    /// Check the camera, the tags and the cart without moving a motor: a
    /// report a second (fps, tags seen and missing, θ, x, the fit's
    /// residual, the latency and its source, encoder, battery, angle
    /// sensor), then a verdict and the next step; exits non-zero when
    /// something must be fixed first. Runs 5 s unless --duration says.
    #[arg(long)]
    pub check: bool,
    /// Seed of the simulated camera's drops and noise, and of `--dither`'s
    /// sequence.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Intrinsics from a folder of board images, a video or a live camera.
    Camera {
        /// Folder of images (.png, .jpg), a video file, or a camera (device
        /// index, /dev/videoN or a GStreamer pipeline).
        input: PathBuf,
        /// chess:COLSxROWS:SQUARE_M (inner corners, square edge in metres),
        /// charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (squares, e.g.
        /// charuco:7x5:0.04:0.03:DICT_5X5_100) or
        /// aprilgrid:COLSxROWS:TAG_M:GAP_M (tag36h11 ids 0… row by row).
        #[arg(long)]
        board: String,
        /// Output OpenCV FileStorage YAML.
        #[arg(short, long, value_name = "cam.yaml")]
        output: PathBuf,
        /// Also write ROS camera_info YAML.
        #[arg(long, value_name = "cam_ros.yaml")]
        ros: Option<PathBuf>,
        /// Keep the principal point at the image centre.
        #[arg(long)]
        fix_principal_point: bool,
        /// Do not estimate k3.
        #[arg(long)]
        fix_k3: bool,
        /// Assume no tangential distortion.
        #[arg(long)]
        zero_tangent: bool,
        /// Most views to use from a video or camera: the sharp ones, one per
        /// pose, spread over the image.
        #[arg(long, default_value_t = 40)]
        max_views: usize,
    },
    /// Extrinsics (rvec, tvec) from an image of a chessboard held flat on the
    /// rig's front plane with known placement; writes a complete rig.toml.
    Rig {
        /// Image of the board (any format OpenCV reads).
        input: PathBuf,
        /// Intrinsics (OpenCV or ROS YAML).
        #[arg(long, value_name = "cam.yaml")]
        calib: PathBuf,
        /// The rig to complete (its pendulum and tags are kept).
        #[arg(long, value_name = "rig.toml")]
        rig_template: PathBuf,
        /// chess:COLSxROWS:SQUARE_M (a chessboard only: inner corners, square edge in metres).
        #[arg(long)]
        board: String,
        /// World position (x,z, m) of the board's first inner corner; board
        /// columns run along +X and rows along −Z, in the plane y = −offset.
        #[arg(long, value_delimiter = ',', value_name = "X,Z", allow_hyphen_values = true)]
        board_origin: Vec<f64>,
        /// Distance of the board plane in front of the pivot axis (toward the camera), m.
        #[arg(long, default_value_t = 0.0)]
        board_offset: f64,
        /// Output rig.toml.
        #[arg(short, long, value_name = "rig.toml")]
        output: PathBuf,
    },
    /// The pivot (from a recording of the rod swinging) and the zero angle
    /// (from a recording of it hanging at rest); writes the rig with rvec,
    /// tvec and the cart tags' dx and dz corrected.
    Pivot {
        /// Recording of the rod let go from upright and swinging freely
        /// (video, image pattern or MCAP; synthetic: dataset generate --motion freefall).
        swing: String,
        /// Recording of the rod hanging still, for the zero angle
        /// (synthetic: dataset generate --motion hang).
        #[arg(long, value_name = "REC")]
        rest: Option<String>,
        /// The rig with calibrated camera and extrinsics.
        #[arg(long, value_name = "rig.toml")]
        rig: PathBuf,
        /// Output rig.toml.
        #[arg(short, long, value_name = "rig.toml")]
        output: PathBuf,
    },
    /// The camera's latency (mid-exposure to arrival) from a `live --mcap`
    /// recording of the cart moving (`live --excite`): the shift that aligns
    /// the camera's cart x with the encoder's; writes it as the rig's `latency_ms`.
    Latency {
        /// Recording with `/camera/image` and `/cart/encoder` (from `live --mcap`).
        recording: PathBuf,
        /// The rig (its cart tags give the camera's x); default the one
        /// attached to the recording (`live --mcap` attaches the rig it ran,
        /// the built-in one included).
        #[arg(long, value_name = "RIG.toml")]
        rig: Option<PathBuf>,
        /// Output rig.toml (the input rig with `latency_ms` set).
        #[arg(short, long, value_name = "RIG.toml")]
        output: PathBuf,
    },
    /// The plant (M, m, l, I, b, pivot and dry friction) from `live --mcap`
    /// recordings of the rod swinging while it hangs (`--controller none`)
    /// and of the cart driven (`--excite`, rod hanging); writes the rig with
    /// its [plant] and the [gains] designed for it.
    Plant {
        /// Recordings (`live --mcap`): /camera/image, /cart/encoder (or cart
        /// tags), and /cart/command for the driven ones.
        #[arg(required = true, value_name = "REC.mcap")]
        recordings: Vec<PathBuf>,
        /// The rig (default: the one attached to the first recording).
        #[arg(long, value_name = "RIG.toml")]
        rig: Option<PathBuf>,
        /// The rod's mass with everything on it, kg (weigh it): the
        /// recordings give only ml and the inertia about the pivot.
        #[arg(long, value_name = "KG", allow_negative_numbers = true)]
        rod_mass: f64,
        /// Pivot to the rod's centre of mass, m (where it balances on a
        /// finger); without it the driven cart's reaction gives ml.
        #[arg(long, value_name = "M", allow_negative_numbers = true)]
        rod_com: Option<f64>,
        /// The cart's mass without the rod, kg (weigh it with the brick and
        /// motors): then the delay from a command to its force is fitted
        /// (unless --force-delay-ms gives it), and only b is left to find.
        /// A motor drive's force hides that delay in the mass. With
        /// --rod-com too, the actuator's gain (force delivered per force
        /// modelled) is fitted with the delay, and written into the rig's
        /// motor_kt.
        #[arg(long, value_name = "KG", allow_negative_numbers = true)]
        cart_mass: Option<f64>,
        /// From a command's stamp to its force acting, ms: the link's
        /// one-way delay (0 for a command written at once, as every driver
        /// does; an NXT's motor telegram over Bluetooth arrives later).
        /// Without it the delay is searched when --cart-mass is given
        /// (with the actuator gain, when --rod-com is too), else taken as 0.
        #[arg(long, value_name = "MS", allow_negative_numbers = true)]
        force_delay_ms: Option<f64>,
        /// Fit the cart's dry (Coulomb) friction too, and write it as the
        /// rig's `coulomb`, which every loop then compensates (a LEGO drive
        /// train has about 0.7 N per motor). It costs b about three times
        /// its precision. Without it the rig's `coulomb` (default 0) is
        /// taken, and a friction the recordings show is warned of.
        #[arg(long)]
        dry_friction: bool,
        /// Recordings of `live --excite ramp` (the rod hanging): the force
        /// each ramp from rest starts the cart at gives its static
        /// friction, written as the rig's `stiction` (needs a dry friction:
        /// --dry-friction, or the rig's `coulomb`). Without them the rig's
        /// `stiction` is kept.
        #[arg(long, value_name = "REC.mcap")]
        breakaway: Vec<PathBuf>,
        /// The gains' four closed-loop poles, s⁻¹ (default -8,-12,-0.3,-1).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_name = "P1,P2,P3,P4")]
        poles: Vec<f64>,
        /// Output rig.toml.
        #[arg(short, long, value_name = "RIG.toml")]
        output: PathBuf,
    },
}
