//! The recordings crate's error type. Errors of other crates and of the
//! libraries underneath are kept whole as each variant's `source()`, so an
//! error chain (`{:#}`) names every cause once, and a caller can match them.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// A file could not be opened, read or written.
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        error: std::io::Error,
    },
    /// The MCAP library could not read a file.
    #[error("{}: not a readable MCAP file", path.display())]
    McapRead {
        /// The file.
        path: PathBuf,
        /// What the MCAP library says.
        #[source]
        error: mcap::McapError,
    },
    /// The MCAP library could not write a file.
    #[error("{}: cannot write the MCAP file", path.display())]
    McapWrite {
        /// The file.
        path: PathBuf,
        /// What the MCAP library says.
        #[source]
        error: mcap::McapError,
    },
    /// SQLite could not read a rosbag2 `.db3` file.
    #[error("{}: not a readable rosbag2 sqlite3 file", path.display())]
    Sqlite {
        /// The file.
        path: PathBuf,
        /// What SQLite says.
        #[source]
        error: rusqlite::Error,
    },
    /// A recording whose content is not what it should be (no image topic,
    /// a bad metadata.yaml, an implausible record length, …).
    #[error("{path}: {reason}")]
    Source {
        /// The file or folder.
        path: String,
        /// Why it cannot be read.
        reason: String,
    },
    /// A message of a JSON topic that does not decode as its type.
    #[error("{}: a {topic} message at {log_time_ns} ns is not a valid {schema}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// Its topic.
        topic: &'static str,
        /// The schema it should follow.
        schema: &'static str,
        /// Its log time.
        log_time_ns: u64,
        /// What serde_json says.
        #[source]
        error: serde_json::Error,
    },
    /// One frame of a recording could not be decoded.
    #[error("{file}: frame {index}")]
    Frame {
        /// The storage file.
        file: String,
        /// 0-based frame index.
        index: usize,
        /// Why.
        #[source]
        error: Box<RecordingError>,
    },
    /// A zstd-compressed message or file that does not decompress.
    #[error("{what}: cannot decompress it (zstd)")]
    Zstd {
        /// The message or file.
        what: String,
        /// What the decoder says.
        #[source]
        error: std::io::Error,
    },
    /// An image message that cannot be turned into pixels.
    #[error("{0}")]
    Image(String),
    /// A message could not be encoded.
    #[error("encoding a {topic} message")]
    Encode {
        /// Its topic.
        topic: String,
        /// What the encoder says.
        #[source]
        error: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A message written on a topic that was never declared.
    #[error("unknown topic `{0}`")]
    UnknownTopic(String),
    /// A recording used after [`crate::recorder::Recorder::finish`].
    #[error("recording already finished")]
    Finished,
    /// The live view's server failed.
    #[error("the Foxglove WebSocket server: {what}")]
    View {
        /// What was being done.
        what: String,
        /// What the foxglove crate says.
        #[source]
        error: foxglove::FoxgloveError,
    },
    /// A rig or camera problem, from the vision crate.
    #[error(transparent)]
    Vision(#[from] pendulum_vision::VisionError),
    /// An output file that could not be written or renamed into place.
    #[error(transparent)]
    Output(#[from] pendulum_outputs::OutputError),
    /// OpenCV failed (decoding or encoding an image).
    #[error("opencv")]
    OpenCv(#[from] opencv::Error),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, RecordingError>;
