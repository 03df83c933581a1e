//! rosbag2's sqlite3 storage (`.db3`): a `topics` table (id, name, type,
//! serialization_format, …) and a `messages` table (id, topic_id,
//! timestamp, data), one row per serialized message.
//!
//! Messages of one topic are read in timestamp order, as `ros2 bag play`
//! does, one row at a time: only their ids and timestamps are held in
//! memory, never the recording.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OpenFlags};

use crate::error::{RecordingError, Result};
use crate::mcap_stream::ChannelInfo;

/// A read-only sqlite3 bag file.
pub struct Db3Stream {
    name: PathBuf,
    conn: Connection,
    topics: Vec<Arc<ChannelInfo>>,
    topic_ids: Vec<i64>,
    selected: Option<Arc<ChannelInfo>>,
    queue: VecDeque<(i64, i64)>,
}

impl std::fmt::Debug for Db3Stream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Db3Stream").field("name", &self.name).finish()
    }
}

/// The tables a rosbag2 sqlite3 file has.
const TABLES: [&str; 2] = ["topics", "messages"];

impl Db3Stream {
    /// Opens a `.db3` file and reads its topics.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_as(path, path)
    }

    /// Opens the sqlite file `file` (a decompressed copy, say), naming it
    /// `name` in errors.
    pub fn open_as(file: &Path, name: &Path) -> Result<Self> {
        let err = |reason: String| RecordingError::Source { path: name.display().to_string(), reason };
        let sql = |error: rusqlite::Error| RecordingError::Sqlite { path: name.to_path_buf(), error };
        let conn = Connection::open_with_flags(file, OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX).map_err(sql)?;
        let tables: Vec<String> = conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
            .and_then(|mut st| st.query_map([], |r| r.get(0))?.collect())
            .map_err(sql)?;
        for t in TABLES {
            if !tables.iter().any(|have| have == t) {
                let have = if tables.is_empty() { "none".to_string() } else { tables.join(", ") };
                return Err(err(format!("not a rosbag2 sqlite3 file: it has no `{t}` table (tables: {have})")));
            }
        }
        let rows: Vec<(i64, String, String, String)> = conn
            .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
            .and_then(|mut st| st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?.collect())
            .map_err(sql)?;
        // the messages table's columns, checked once rather than on the first frame
        conn.prepare("SELECT id, topic_id, timestamp, data FROM messages LIMIT 0").map_err(sql)?;
        let topic_ids = rows.iter().map(|r| r.0).collect();
        let topics = rows
            .into_iter()
            .map(|(_, topic, schema_name, message_encoding)| Arc::new(ChannelInfo { topic, message_encoding, schema_name, schema_encoding: "ros2msg".into() }))
            .collect();
        Ok(Self { name: name.to_path_buf(), conn, topics, topic_ids, selected: None, queue: VecDeque::new() })
    }

    /// The topics, in the order of their ids.
    pub fn topics(&self) -> &[Arc<ChannelInfo>] {
        &self.topics
    }

    /// Chooses the topic [`Self::next_message`] reads; returns its message
    /// count (0 when the file has no such topic).
    pub fn select(&mut self, topic: &str) -> Result<usize> {
        self.queue.clear();
        self.selected = None;
        let Some(k) = self.topics.iter().position(|t| t.topic == topic) else { return Ok(0) };
        let queue: VecDeque<(i64, i64)> = self
            .conn
            .prepare("SELECT id, timestamp FROM messages WHERE topic_id = ?1 ORDER BY timestamp, id")
            .and_then(|mut st| st.query_map([self.topic_ids[k]], |r| Ok((r.get(0)?, r.get(1)?)))?.collect())
            .map_err(|e| self.err(e))?;
        self.selected = Some(self.topics[k].clone());
        self.queue = queue;
        Ok(self.queue.len())
    }

    /// Messages left of the selected topic; None before [`Self::select`]
    /// found it.
    pub fn queued(&self) -> Option<usize> {
        self.selected.as_ref().map(|_| self.queue.len())
    }

    fn err(&self, error: rusqlite::Error) -> RecordingError {
        RecordingError::Sqlite { path: self.name.clone(), error }
    }

    /// The next message of the selected topic: its channel, timestamp (ns)
    /// and serialized bytes. None at the end, or before [`Self::select`].
    pub fn next_message(&mut self) -> Option<Result<(Arc<ChannelInfo>, u64, Vec<u8>)>> {
        let channel = self.selected.clone()?;
        let (id, timestamp) = self.queue.pop_front()?;
        let data = self.conn.query_row("SELECT data FROM messages WHERE id = ?1", [id], |r| r.get::<_, Vec<u8>>(0)).map_err(|e| self.err(e));
        Some(data.map(|d| (channel, timestamp.max(0) as u64, d)))
    }
}
