//! rosbag2 recordings as `ros2 bag record` leaves them: a folder with a
//! `metadata.yaml` and its storage files (`.mcap` or sqlite3 `.db3`), or one
//! storage file on its own.
//!
//! This module answers *which files, in which order, stored how*; the
//! messages themselves are read by [`crate::mcap_stream`] and
//! [`crate::db3`], and turned into frames by [`crate::bag_source`].

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{RecordingError, Result};

/// The metadata file of a rosbag2 folder.
pub const METADATA_FILE: &str = "metadata.yaml";

/// How a storage file holds its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageKind {
    /// MCAP (rosbag2's `mcap` storage, and our own datasets).
    Mcap,
    /// SQLite 3 with rosbag2's `topics` and `messages` tables.
    Sqlite3,
}

impl StorageKind {
    /// From rosbag2's `storage_identifier`.
    pub fn from_identifier(id: &str) -> Option<Self> {
        match id {
            "mcap" => Some(Self::Mcap),
            "sqlite3" => Some(Self::Sqlite3),
            _ => None,
        }
    }
}

/// One storage file of a recording, with what it takes to read it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StorageFile {
    /// The file.
    pub path: PathBuf,
    /// Its storage format (after decompression).
    pub kind: StorageKind,
    /// The whole file is one zstd stream (rosbag2's `compression_mode: file`).
    pub file_zstd: bool,
}

/// A recording resolved to its storage files, in reading order.
#[derive(Debug, Clone, PartialEq)]
pub struct BagPlan {
    /// What the user named (the folder or the file), for messages.
    pub name: String,
    /// Storage files in the order `relative_file_paths` gives.
    pub files: Vec<StorageFile>,
    /// Message count per topic, from metadata.yaml (empty for a lone file).
    pub topic_counts: Vec<TopicCount>,
}

/// A topic of metadata.yaml's `topics_with_message_count`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicCount {
    /// Topic name.
    pub topic: String,
    /// Message type (`sensor_msgs/msg/Image`, …).
    pub type_name: String,
    /// Messages recorded on it.
    pub count: u64,
}

#[derive(Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Metadata,
}

#[derive(Deserialize)]
struct Metadata {
    /// Required, though unread: it marks a rosbag2 metadata file. The fields
    /// below have kept their meaning from version 4 to 9 (Jazzy).
    #[allow(dead_code)]
    version: u32,
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    topics_with_message_count: Vec<TopicWithCount>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

#[derive(Deserialize)]
struct TopicWithCount {
    topic_metadata: TopicMetadata,
    #[serde(default)]
    message_count: u64,
}

#[derive(Deserialize)]
struct TopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
}

fn bad(path: &Path, reason: impl Into<String>) -> RecordingError {
    RecordingError::Source { path: path.display().to_string(), reason: reason.into() }
}

/// One line from a possibly multi-line parser message.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Whether a rosbag2 compression setting is off.
fn off(s: &str) -> bool {
    s.is_empty() || s.eq_ignore_ascii_case("none")
}

impl BagPlan {
    /// Reads `dir/metadata.yaml` and checks that every storage file it names
    /// is there.
    pub fn from_dir(dir: &Path) -> Result<Self> {
        let meta_path = dir.join(METADATA_FILE);
        if !meta_path.is_file() {
            return Err(bad(dir, "a folder without metadata.yaml is not a rosbag2 bag (point track at the .mcap or .db3 file inside it, or restore metadata.yaml with `ros2 bag reindex`)"));
        }
        let text = std::fs::read_to_string(&meta_path).map_err(|error| RecordingError::Io { path: meta_path.clone(), error })?;
        let opts = serde_saphyr::options! { with_snippet: false };
        let file: MetadataFile = serde_saphyr::from_str_with_options(&text, opts).map_err(|e| bad(&meta_path, format!("not a rosbag2 metadata file: {}", one_line(&e.to_string()))))?;
        let m = file.rosbag2_bagfile_information;
        let kind = StorageKind::from_identifier(&m.storage_identifier)
            .ok_or_else(|| bad(&meta_path, format!("storage_identifier `{}` is not supported (mcap, sqlite3)", m.storage_identifier)))?;
        // `message` compression needs nothing here: each payload is a zstd
        // frame, told by its magic when it is decoded (crate::bag_source)
        let file_zstd = match (off(&m.compression_mode), m.compression_mode.to_ascii_lowercase().as_str()) {
            (true, _) => false,
            (false, mode @ ("file" | "message")) => {
                if !m.compression_format.eq_ignore_ascii_case("zstd") {
                    return Err(bad(&meta_path, format!("compression_format `{}` cannot be decoded (zstd is)", m.compression_format)));
                }
                mode == "file"
            }
            (false, _) => return Err(bad(&meta_path, format!("compression_mode `{}` is not one of none, file, message", m.compression_mode))),
        };
        if m.relative_file_paths.is_empty() {
            return Err(bad(&meta_path, "relative_file_paths names no storage file"));
        }
        let mut files = Vec::with_capacity(m.relative_file_paths.len());
        for rel in &m.relative_file_paths {
            files.push(StorageFile { path: resolve(dir, rel).ok_or_else(|| bad(&meta_path, format!("names `{rel}`, which is not in {}", dir.display())))?, kind, file_zstd });
        }
        let topic_counts = m.topics_with_message_count.into_iter().map(|t| TopicCount { topic: t.topic_metadata.name, type_name: t.topic_metadata.type_name, count: t.message_count }).collect();
        Ok(Self { name: dir.display().to_string(), files, topic_counts })
    }

    /// A lone storage file: `.mcap`, `.db3`, either with `.zstd` after it,
    /// or an MCAP or SQLite file by its first bytes. None when it is neither
    /// (a video, say).
    pub fn from_file(path: &Path) -> Result<Option<Self>> {
        let Some(file) = storage_file(path)? else { return Ok(None) };
        Ok(Some(Self { name: path.display().to_string(), files: vec![file], topic_counts: Vec::new() }))
    }
}

/// A storage path of metadata.yaml inside `dir`. Bags of metadata version 3
/// and older give paths that start with the bag folder's own name; rosbag2
/// and the `rosbags` library read those by their file name, and so does this.
fn resolve(dir: &Path, rel: &str) -> Option<PathBuf> {
    let direct = dir.join(rel);
    if direct.is_file() {
        return Some(direct);
    }
    let by_name = dir.join(Path::new(rel).file_name()?);
    by_name.is_file().then_some(by_name)
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

fn storage_file(path: &Path) -> Result<Option<StorageFile>> {
    let lower = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let (inner, file_zstd) = match lower.strip_suffix(".zstd") {
        Some(inner) => (inner, true),
        None => (lower.as_str(), false),
    };
    let by_ext = if inner.ends_with(".mcap") {
        Some(StorageKind::Mcap)
    } else if inner.ends_with(".db3") {
        Some(StorageKind::Sqlite3)
    } else {
        None
    };
    if let Some(kind) = by_ext {
        return Ok(Some(StorageFile { path: path.to_path_buf(), kind, file_zstd }));
    }
    if file_zstd {
        return Err(bad(path, "a zstd-compressed file, but not of a .mcap or .db3 storage file"));
    }
    let mut head = [0u8; 16];
    let n = File::open(path).and_then(|mut f| read_up_to(&mut f, &mut head)).map_err(|error| RecordingError::Io { path: path.to_path_buf(), error })?;
    let head = &head[..n];
    let kind = if head.starts_with(MCAP_MAGIC) {
        Some(StorageKind::Mcap)
    } else if head.starts_with(SQLITE_MAGIC) {
        Some(StorageKind::Sqlite3)
    } else {
        None
    };
    Ok(kind.map(|kind| StorageFile { path: path.to_path_buf(), kind, file_zstd: false }))
}

fn read_up_to(f: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_meta(dir: &Path, body: &str) {
        std::fs::write(dir.join(METADATA_FILE), body).unwrap();
    }

    const META: &str = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  relative_file_paths:\n    - old/b_1.db3\n    - a_0.db3\n  topics_with_message_count:\n    - topic_metadata:\n        name: /cam\n        type: sensor_msgs/msg/Image\n        serialization_format: cdr\n        offered_qos_profiles: ''\n      message_count: 7\n  compression_format: ''\n  compression_mode: ''\n";

    #[test]
    fn metadata_gives_files_in_its_order_and_counts() {
        let d = tempfile::tempdir().unwrap();
        write_meta(d.path(), META);
        std::fs::write(d.path().join("a_0.db3"), b"").unwrap();
        std::fs::write(d.path().join("b_1.db3"), b"").unwrap();
        let plan = BagPlan::from_dir(d.path()).unwrap();
        let names: Vec<_> = plan.files.iter().map(|f| f.path.file_name().unwrap().to_str().unwrap().to_string()).collect();
        assert_eq!(names, ["b_1.db3", "a_0.db3"], "metadata order, and the old-style path found by its file name");
        assert!(plan.files.iter().all(|f| f.kind == StorageKind::Sqlite3 && !f.file_zstd));
        assert_eq!(plan.topic_counts, [TopicCount { topic: "/cam".into(), type_name: "sensor_msgs/msg/Image".into(), count: 7 }]);
    }

    #[test]
    fn metadata_errors_name_the_problem() {
        let d = tempfile::tempdir().unwrap();
        let err = |body: &str| {
            write_meta(d.path(), body);
            BagPlan::from_dir(d.path()).unwrap_err().to_string()
        };
        std::fs::write(d.path().join("a_0.db3"), b"").unwrap();
        let e = err(META);
        assert!(e.contains("metadata.yaml") && e.contains("old/b_1.db3"), "{e}");
        std::fs::write(d.path().join("b_1.db3"), b"").unwrap();
        let e = err(&META.replace("sqlite3", "hdf5"));
        assert!(e.contains("storage_identifier `hdf5`"), "{e}");
        let e = err(&META.replace("compression_format: ''", "compression_format: lz77").replace("compression_mode: ''", "compression_mode: FILE"));
        assert!(e.contains("compression_format `lz77`"), "{e}");
        let e = err("rosbag2_bagfile_information:\n  version: [\n");
        assert!(e.contains("not a rosbag2 metadata file") && !e.contains('\n'), "{e}");
        std::fs::remove_file(d.path().join(METADATA_FILE)).unwrap();
        let e = BagPlan::from_dir(d.path()).unwrap_err().to_string();
        assert!(e.contains("without metadata.yaml"), "{e}");
    }

    #[test]
    fn file_compression_modes() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a_0.db3.zstd"), b"").unwrap();
        write_meta(d.path(), &META.replace("    - old/b_1.db3\n", "").replace("a_0.db3", "a_0.db3.zstd").replace("compression_format: ''", "compression_format: zstd").replace("compression_mode: ''", "compression_mode: FILE"));
        let plan = BagPlan::from_dir(d.path()).unwrap();
        assert!(plan.files[0].file_zstd);
    }

    #[test]
    fn lone_files_by_extension_or_magic() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.bin");
        std::fs::write(&p, b"SQLite format 3\0rest").unwrap();
        assert_eq!(BagPlan::from_file(&p).unwrap().unwrap().files[0].kind, StorageKind::Sqlite3);
        std::fs::write(&p, b"\x89MCAP0\r\nrest").unwrap();
        assert_eq!(BagPlan::from_file(&p).unwrap().unwrap().files[0].kind, StorageKind::Mcap);
        std::fs::write(&p, b"RIFF").unwrap();
        assert!(BagPlan::from_file(&p).unwrap().is_none());
        let z = d.path().join("y.mcap.zstd");
        std::fs::write(&z, b"").unwrap();
        let f = &BagPlan::from_file(&z).unwrap().unwrap().files[0];
        assert!(f.kind == StorageKind::Mcap && f.file_zstd);
    }
}
