//! Frames on disk: `len u32 LE | crc32 u32 LE | bincode payload`, written
//! in chunks, read back up to the last whole record.

use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::sample::{Header, Record, FORMAT_VERSION, MAGIC};

/// A chunk is written (one `write`) when this many bytes are buffered.
pub const CHUNK_BYTES: usize = 64 * 1024;
/// No frame is larger (a plan is ~180 kB): a larger length is corruption.
const MAX_FRAME: usize = 16 << 20;

/// A log that cannot be written or opened.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{path}: {source}")]
    Io {
        /// The log.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a slosh log, or one of another format version.
    #[error("{path}: {reason}")]
    Format {
        /// The log.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The output path is unsafe or unusable.
    #[error(transparent)]
    Out(#[from] slosh_outfile::OutError),
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Append one frame holding `v` to `buf`.
fn encode<T: Serialize>(v: &T, buf: &mut Vec<u8>) -> Result<(), String> {
    let payload = bincode::serde::encode_to_vec(v, config()).map_err(|e| e.to_string())?;
    buf.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    buf.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    buf.extend_from_slice(&payload);
    Ok(())
}

/// Writes a log: header first, then records, chunk by chunk.
pub struct Writer {
    file: File,
    path: PathBuf,
    buf: Vec<u8>,
    records: u64,
    bytes: u64,
}

impl Writer {
    /// Create (or replace) the log at `path` and write its header. The log
    /// is visible there while it grows (a crash keeps it up to its last
    /// chunk); whatever was at `path`, a link included, is replaced, never
    /// written through.
    pub fn create(path: &Path, header: &Header) -> Result<Self, RecordError> {
        let file = slosh_outfile::create_fresh(path).map_err(RecordError::from)?;
        Self::start(file, path, header)
    }

    /// Write the header to `file`, the log called `path`.
    fn start(file: File, path: &Path, header: &Header) -> Result<Self, RecordError> {
        let mut w = Self {
            file,
            path: path.to_path_buf(),
            buf: Vec::with_capacity(2 * CHUNK_BYTES),
            records: 0,
            bytes: 0,
        };
        w.buf.extend_from_slice(MAGIC);
        encode(header, &mut w.buf).map_err(|reason| RecordError::Format {
            path: path.to_path_buf(),
            reason,
        })?;
        // The header reaches the file at once: a log that crashed before
        // its first chunk still says what it was.
        w.flush()?;
        Ok(w)
    }

    /// Add a record; a full chunk goes to the file.
    pub fn push(&mut self, r: &Record) -> Result<(), RecordError> {
        encode(r, &mut self.buf).map_err(|reason| RecordError::Format {
            path: self.path.clone(),
            reason,
        })?;
        self.records += 1;
        if self.buf.len() >= CHUNK_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// Hand what is buffered to the file (one write).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        self.file
            .write_all(&self.buf)
            .map_err(|source| RecordError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.bytes += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }

    /// Write the rest and the end marker (an empty frame: no record
    /// encodes to zero bytes), and sync the file to disk; returns
    /// (records, bytes). A log without the marker was cut.
    pub fn finish(mut self) -> Result<(u64, u64), RecordError> {
        self.buf.extend_from_slice(&0u32.to_le_bytes());
        self.buf
            .extend_from_slice(&crc32fast::hash(&[]).to_le_bytes());
        self.flush()?;
        self.file.sync_all().map_err(|source| RecordError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok((self.records, self.bytes))
    }

    /// Records pushed so far.
    pub fn records(&self) -> u64 {
        self.records
    }
}

/// Write a whole log at `path`: into a new temporary file beside it,
/// filled by `fill`, synced, then renamed over `path`; on any error the
/// temporary file is removed, so a failed write leaves nothing behind.
/// Returns (records, bytes).
pub fn write_log(
    path: &Path,
    header: &Header,
    fill: impl FnOnce(&mut Writer) -> Result<(), RecordError>,
) -> Result<(u64, u64), RecordError> {
    let partial = slosh_outfile::Partial::create(path).map_err(RecordError::from)?;
    let file = partial
        .file()
        .try_clone()
        .map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    let mut w = Writer::start(file, path, header)?;
    fill(&mut w)?;
    let done = w.finish()?;
    partial.commit().map_err(RecordError::from)?;
    Ok(done)
}

/// How reading a log ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// Every byte was a whole, intact record, up to the end marker.
    Complete,
    /// The file ends after a whole record but without the end marker: the
    /// writer stopped between chunks (a crash, a kill, a full disk).
    Cut {
        /// Byte offset where the file ends.
        offset: u64,
    },
    /// The file ends inside a record (a writer that crashed or is still
    /// writing): reading stopped before it.
    Truncated {
        /// Byte offset of the partial record.
        offset: u64,
    },
    /// A record's checksum or contents are wrong: reading stopped there.
    Corrupt {
        /// Byte offset of the bad record.
        offset: u64,
        /// What was wrong.
        reason: String,
    },
}

impl End {
    /// One line for people: where reading stopped, after how many records.
    pub fn describe(&self, records: u64) -> String {
        match self {
            End::Complete => format!("{records} records, complete"),
            End::Cut { offset } => format!(
                "{records} records; the file ends at byte {offset} without its end marker (cut: the writer stopped)"
            ),
            End::Truncated { offset } => format!(
                "{records} records; the file ends inside the record at byte {offset} (truncated)"
            ),
            End::Corrupt { offset, reason } => {
                format!("{records} records; stopped at the record at byte {offset}: {reason}")
            }
        }
    }
}

/// Reads a log record by record.
pub struct Reader {
    input: BufReader<File>,
    path: PathBuf,
    offset: u64,
    records: u64,
    end: Option<End>,
    header: Header,
    buf: Vec<u8>,
}

enum Frame {
    Whole(Vec<u8>),
    Partial,
    Bad(String),
    Eof,
}

fn read_frame(input: &mut impl Read, buf: &mut Vec<u8>) -> std::io::Result<Frame> {
    let mut head = [0u8; 8];
    let mut got = 0;
    while got < head.len() {
        match input.read(&mut head[got..])? {
            0 if got == 0 => return Ok(Frame::Eof),
            0 => return Ok(Frame::Partial),
            n => got += n,
        }
    }
    let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
    let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    if len > MAX_FRAME {
        return Ok(Frame::Bad(format!("length {len} > {MAX_FRAME}")));
    }
    buf.resize(len, 0);
    let mut got = 0;
    while got < len {
        match input.read(&mut buf[got..])? {
            0 => return Ok(Frame::Partial),
            n => got += n,
        }
    }
    if crc32fast::hash(buf) != crc {
        return Ok(Frame::Bad("checksum mismatch".into()));
    }
    Ok(Frame::Whole(std::mem::take(buf)))
}

fn decode<T: DeserializeOwned>(payload: &[u8]) -> Result<T, String> {
    match bincode::serde::decode_from_slice::<T, _>(payload, config()) {
        Ok((v, n)) if n == payload.len() => Ok(v),
        Ok((_, n)) => Err(format!("{} bytes left over", payload.len() - n)),
        Err(e) => Err(e.to_string()),
    }
}

impl Reader {
    /// Open a log and read its header (errors: not a log, another format
    /// version, an unreadable header).
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let fmt = |reason: String| RecordError::Format {
            path: path.to_path_buf(),
            reason,
        };
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut input = BufReader::with_capacity(1 << 20, File::open(path).map_err(io)?);
        let mut magic = [0u8; 8];
        input
            .read_exact(&mut magic)
            .map_err(|_| fmt("not a slosh log (shorter than its magic)".into()))?;
        if &magic != MAGIC {
            return Err(fmt("not a slosh log (no SLOSHLOG magic)".into()));
        }
        let mut buf = Vec::new();
        let payload = match read_frame(&mut input, &mut buf).map_err(io)? {
            Frame::Whole(p) => p,
            Frame::Partial | Frame::Eof => return Err(fmt("header: truncated".into())),
            Frame::Bad(e) => return Err(fmt(format!("header: {e}"))),
        };
        // The version leads the header: read it alone first, so a log of
        // another version is named as such, not as an unreadable header.
        let format = bincode::serde::decode_from_slice::<u32, _>(&payload, config())
            .map_err(|e| fmt(format!("header: {e}")))?
            .0;
        if format != FORMAT_VERSION {
            return Err(fmt(format!(
                "format version {format} (this build reads {FORMAT_VERSION})"
            )));
        }
        let header: Header = decode(&payload).map_err(|e| fmt(format!("header: {e}")))?;
        let offset = input.stream_position_lossy();
        Ok(Self {
            input,
            path: path.to_path_buf(),
            offset,
            records: 0,
            end: None,
            header,
            buf,
        })
    }

    /// The log's header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Records read so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// How reading ended (None until it has).
    pub fn end(&self) -> Option<&End> {
        self.end.as_ref()
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

trait Position {
    fn stream_position_lossy(&mut self) -> u64;
}

impl Position for BufReader<File> {
    fn stream_position_lossy(&mut self) -> u64 {
        use std::io::Seek;
        self.stream_position().unwrap_or(0)
    }
}

impl Iterator for Reader {
    type Item = Record;

    fn next(&mut self) -> Option<Record> {
        if self.end.is_some() {
            return None;
        }
        let at = self.offset;
        let stop = |r: &mut Self, e: End| {
            r.end = Some(e);
            None
        };
        match read_frame(&mut self.input, &mut self.buf) {
            Err(e) => stop(
                self,
                End::Corrupt {
                    offset: at,
                    reason: e.to_string(),
                },
            ),
            Ok(Frame::Eof) => stop(self, End::Cut { offset: at }),
            Ok(Frame::Whole(p)) if p.is_empty() => {
                let after = read_frame(&mut self.input, &mut self.buf);
                let end = match after {
                    Ok(Frame::Eof) => End::Complete,
                    _ => End::Corrupt {
                        offset: at + 8,
                        reason: "data after the end marker".into(),
                    },
                };
                stop(self, end)
            }
            Ok(Frame::Partial) => stop(self, End::Truncated { offset: at }),
            Ok(Frame::Bad(reason)) => stop(self, End::Corrupt { offset: at, reason }),
            Ok(Frame::Whole(p)) => match decode::<Record>(&p) {
                Ok(r) => {
                    self.offset = at + 8 + p.len() as u64;
                    self.records += 1;
                    self.buf = p;
                    Some(r)
                }
                Err(reason) => stop(self, End::Corrupt { offset: at, reason }),
            },
        }
    }
}
