//! Streaming MCAP reading in constant memory: records are pulled from the
//! file through mcap's sans-io `LinearReader`, chunk by chunk, so a
//! recording of any length never sits in memory whole.
//!
//! Record and chunk lengths are capped by what the file can hold (see
//! [`record_length_limit`]): a corrupt length is an error naming the file,
//! never an attempt to allocate it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{RecordingError, Result};

/// A channel with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic name.
    pub topic: String,
    /// Message encoding (`json`, `protobuf`, `cdr`, …).
    pub message_encoding: String,
    /// Schema name (`foxglove.RawImage`, `sensor_msgs/msg/Image`, …).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `jsonschema`, `ros2msg`, …).
    pub schema_encoding: String,
}

/// One item of the data section.
#[derive(Debug, Clone)]
pub enum McapItem {
    /// A message.
    Message {
        /// Its channel.
        channel: Arc<ChannelInfo>,
        /// Log time, ns.
        log_time_ns: u64,
        /// Payload.
        data: Vec<u8>,
    },
    /// An attachment.
    Attachment {
        /// Name.
        name: String,
        /// Media type.
        media_type: String,
        /// Bytes.
        data: Vec<u8>,
    },
    /// A metadata record.
    Metadata {
        /// Name.
        name: String,
        /// Entries.
        entries: BTreeMap<String, String>,
    },
}

/// A pull reader over an MCAP file's data section.
pub struct McapStream {
    path: PathBuf,
    input: Box<dyn Read + Send>,
    reader: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    past_data_end: bool,
}

impl std::fmt::Debug for McapStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapStream").field("path", &self.path).finish()
    }
}

/// Read size per request (the reader asks for what it needs; this caps it).
const READ_CHUNK: usize = 1 << 20;

/// How many times its compressed size a chunk may decompress to: LZ4, the
/// writers' usual codec, cannot pass about 255:1.
const MAX_RATIO: u64 = 256;
/// The cap on any record for small files (a 1 kB file may hold a 64 MB
/// chunk of zeros).
const MIN_LIMIT: u64 = 64 << 20;
/// The cap for streams of unknown length (a whole-file zstd stream) and for
/// any file: no single record of ours comes near it.
const MAX_LIMIT: u64 = 4 << 30;

/// The longest record (and decompressed chunk) a file of `file_len` bytes
/// is taken to hold: `MAX_RATIO` times its length, within 64 MiB … 4 GiB.
/// None (unknown length) gives the upper bound.
pub fn record_length_limit(file_len: Option<u64>) -> usize {
    let limit = file_len.map_or(MAX_LIMIT, |n| n.saturating_mul(MAX_RATIO).clamp(MIN_LIMIT, MAX_LIMIT));
    usize::try_from(limit).unwrap_or(usize::MAX)
}

impl McapStream {
    /// Opens a file.
    pub fn open(path: &Path) -> Result<Self> {
        let io = |error| RecordingError::Io { path: path.to_path_buf(), error };
        let file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        Ok(Self::from_reader(path, Box::new(file), Some(len)))
    }

    /// Reads MCAP bytes from `input` (a decompressing reader, say), of
    /// `len` bytes when known; `path` names it in errors.
    pub fn from_reader(path: &Path, input: Box<dyn Read + Send>, len: Option<u64>) -> Self {
        let reader = LinearReader::new_with_options(LinearReaderOptions::default().with_record_length_limit(record_length_limit(len)));
        Self { path: path.to_path_buf(), input, reader, schemas: HashMap::new(), channels: HashMap::new(), past_data_end: false }
    }

    fn err(&self, error: mcap::McapError) -> RecordingError {
        RecordingError::McapRead { path: self.path.clone(), error }
    }

    /// The next message, attachment or metadata record; None at the end.
    pub fn next_item(&mut self) -> Option<Result<McapItem>> {
        loop {
            let event = match self.reader.next_event()? {
                Ok(e) => e,
                Err(e) => return Some(Err(self.err(e))),
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need.clamp(1, READ_CHUNK));
                    match self.input.read(buf) {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => return Some(Err(RecordingError::Io { path: self.path.clone(), error: e })),
                    }
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => return Some(Err(self.err(e))),
                    };
                    if self.past_data_end {
                        continue;
                    }
                    match record {
                        Record::Schema { header, data } => {
                            let _ = data;
                            self.schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
                        }
                        Record::Channel(c) => {
                            let (schema_name, schema_encoding) = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                            let info = ChannelInfo { topic: c.topic.clone(), message_encoding: c.message_encoding.clone(), schema_name, schema_encoding };
                            self.channels.insert(c.id, Arc::new(info));
                        }
                        Record::Message { header, data } => {
                            let Some(channel) = self.channels.get(&header.channel_id).cloned() else {
                                let reason = format!("not a readable MCAP file: a message on unknown channel {}", header.channel_id);
                                return Some(Err(RecordingError::Source { path: self.path.display().to_string(), reason }));
                            };
                            return Some(Ok(McapItem::Message { channel, log_time_ns: header.log_time, data: data.into_owned() }));
                        }
                        Record::Attachment { header, data, .. } => {
                            return Some(Ok(McapItem::Attachment { name: header.name.clone(), media_type: header.media_type.clone(), data: data.into_owned() }));
                        }
                        Record::Metadata(m) => return Some(Ok(McapItem::Metadata { name: m.name.clone(), entries: m.metadata.clone() })),
                        Record::DataEnd(_) => self.past_data_end = true,
                        _ => {}
                    }
                }
            }
        }
    }
}

impl Iterator for McapStream {
    type Item = Result<McapItem>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_item()
    }
}

/// An MCAP file's summary section (channels, statistics, attachment
/// index), read by seeking to the footer: a few kB of I/O whatever the
/// file's size. None when the file has no summary (a writer that stopped
/// early, say).
pub fn read_summary(path: &Path) -> Result<Option<mcap::Summary>> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::Seek;
    let io = |error| RecordingError::Io { path: path.to_path_buf(), error };
    let bad = |error: mcap::McapError| RecordingError::McapRead { path: path.to_path_buf(), error };
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut reader = SummaryReader::new_with_options(SummaryReaderOptions::default().with_record_length_limit(record_length_limit(Some(len))));
    while let Some(event) = reader.next_event() {
        match event.map_err(bad)? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(io)?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(io)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// The record a summary index points at (`offset`, `length`: opcode, u64
/// length and body), read on its own; `what` names it in errors.
fn read_indexed_record(path: &Path, offset: u64, length: u64, what: &str) -> Result<Vec<u8>> {
    use std::io::{Seek, SeekFrom};
    let io = |error| RecordingError::Io { path: path.to_path_buf(), error };
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    // the record lies inside the file and holds at least its header
    if length < 9 || offset.checked_add(length).is_none_or(|end| end > len) {
        return Err(RecordingError::Source { path: path.display().to_string(), reason: format!("{what}: the index gives {length} bytes at offset {offset}, past the file's {len} bytes") });
    }
    file.seek(SeekFrom::Start(offset)).map_err(io)?;
    let mut record = vec![0u8; length as usize];
    file.read_exact(&mut record).map_err(io)?;
    Ok(record)
}

/// The error for an index that points at another kind of record.
fn not_that_record(path: &Path, what: &str) -> RecordingError {
    RecordingError::Source { path: path.display().to_string(), reason: format!("{what}: the index points at another kind of record") }
}

/// The bytes of the attachment called `name`, found through the summary's
/// attachment index (only that record is read). None when the file has no
/// summary or no such attachment.
pub fn read_attachment(path: &Path, name: &str) -> Result<Option<Vec<u8>>> {
    let Some(summary) = read_summary(path)? else { return Ok(None) };
    let Some(index) = summary.attachment_indexes.iter().find(|a| a.name == name) else { return Ok(None) };
    let what = format!("attachment `{name}`");
    let record = read_indexed_record(path, index.offset, index.length, &what)?;
    match mcap::parse_record(record[0], &record[9..]) {
        Ok(Record::Attachment { data, .. }) => Ok(Some(data.into_owned())),
        Ok(_) => Err(not_that_record(path, &what)),
        Err(error) => Err(RecordingError::McapRead { path: path.to_path_buf(), error }),
    }
}

/// The metadata record `name` of an MCAP file, through its summary's index
/// (nothing else is read); None when the file has no summary or no such record.
pub fn read_metadata(path: &Path, name: &str) -> Result<Option<std::collections::BTreeMap<String, String>>> {
    let Some(summary) = read_summary(path)? else { return Ok(None) };
    let Some(index) = summary.metadata_indexes.iter().find(|m| m.name == name) else { return Ok(None) };
    let what = format!("metadata `{name}`");
    let record = read_indexed_record(path, index.offset, index.length, &what)?;
    match mcap::parse_record(record[0], &record[9..]) {
        Ok(Record::Metadata(m)) => Ok(Some(m.metadata)),
        Ok(_) => Err(not_that_record(path, &what)),
        Err(error) => Err(RecordingError::McapRead { path: path.to_path_buf(), error }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small recording: one chunk of 50 messages, uncompressed (so the
    /// records inside it can be corrupted in place) or LZ4.
    fn recording(dir: &Path, compression: Option<mcap::Compression>) -> PathBuf {
        let path = dir.join(format!("r-{}.mcap", compression.is_some()));
        let mut w = mcap::WriteOptions::new().compression(compression).create(std::io::BufWriter::new(File::create(&path).unwrap())).unwrap();
        let sid = w.add_schema("pendulum.Encoder", "jsonschema", b"{}").unwrap();
        let ch = w.add_channel(sid, "/cart/encoder", "json", &BTreeMap::new()).unwrap();
        for k in 0..50u32 {
            let header = mcap::records::MessageHeader { channel_id: ch, sequence: k, log_time: k as u64, publish_time: k as u64 };
            w.write_to_known_channel(&header, format!("{{\"t\":{k},\"x\":0}}").as_bytes()).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        path
    }

    /// Offset of the body of the first record with `opcode` after the magic.
    fn record_body(bytes: &[u8], opcode: u8) -> usize {
        let mut at = 8;
        loop {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            if bytes[at] == opcode {
                return at + 9;
            }
            at += 9 + len;
        }
    }

    fn read_all(path: &Path) -> Result<usize> {
        let mut n = 0;
        for item in McapStream::open(path)? {
            item?;
            n += 1;
        }
        Ok(n)
    }

    #[test]
    fn corrupt_lengths_are_errors_not_allocations() {
        let dir = tempfile::tempdir().unwrap();
        let plain = recording(dir.path(), None);
        let lz4 = recording(dir.path(), Some(mcap::Compression::Lz4));
        const CHUNK: u8 = 0x06;
        // a chunk's body: start, end and uncompressed size (u64 each), crc
        // (u32), compression (u32 length + text), records' length (u64),
        // then its records: opcode and u64 length each
        let cases: [(&str, &Path, fn(usize) -> usize); 3] = [
            ("a record in a chunk", &plain, |chunk| chunk + 8 + 8 + 8 + 4 + 4 + 8 + 1),
            ("a chunk's uncompressed size", &lz4, |chunk| chunk + 16),
            ("a chunk's length", &lz4, |chunk| chunk - 8),
        ];
        for (what, good, field) in cases {
            assert_eq!(read_all(good).unwrap(), 50);
            let mut bad = std::fs::read(good).unwrap();
            let at = field(record_body(&bad, CHUNK));
            // 8 EB
            bad[at..at + 8].copy_from_slice(&(1u64 << 63).to_le_bytes());
            let path = dir.path().join("bad.mcap");
            std::fs::write(&path, &bad).unwrap();
            let e = read_all(&path).expect_err(what);
            assert!(matches!(e, RecordingError::McapRead { .. }), "{what}: {e:?}");
            assert!(e.to_string().starts_with(&path.display().to_string()), "{what}: the file is named: {e}");
        }
    }

    #[test]
    fn limits_follow_the_file_size() {
        assert_eq!(record_length_limit(Some(0)), 64 << 20);
        assert_eq!(record_length_limit(Some(1 << 20)), 256 << 20);
        assert_eq!(record_length_limit(Some(1 << 40)), 4 << 30);
        assert_eq!(record_length_limit(None), 4 << 30);
    }
}
