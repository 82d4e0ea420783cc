//! The flight-recorder log of a slosh run.
//!
//! A log is a file of frames: the 8-byte magic `SLOSHLOG`, then one frame
//! holding the [`Header`] (scenario text, versions, git revision, layout
//! tag), then one frame per [`Record`] (a received sample and when it was
//! received). A frame is `len: u32 LE | crc32(payload): u32 LE | payload`,
//! the payload bincode 2 (serde, standard configuration). The [`Writer`]
//! writes whole frames in chunks and hands each chunk to the OS at once, so
//! a crashed writer loses at most its last chunk; the [`Reader`] reads up
//! to the last whole, intact record and says where and why it stopped.

#![warn(missing_docs)]

mod csv_export;
mod frame;
mod mcap_export;
mod sample;
pub mod view;

pub use csv_export::{export_csv, Exported, CSV_FILES};
pub use frame::{write_log, End, Reader, RecordError, Writer, CHUNK_BYTES};
pub use mcap_export::{export_mcap, schema};
pub use sample::{Header, PlanRecord, Record, ReplanMessage, Sample, FORMAT_VERSION, MAGIC};
