//! The run's MCAP file: one JSON channel with a JSON schema per stream (what Foxglove Studio
//! reads without a plugin), uncompressed.

use super::RecorderError;
use super::fields::{Recorded, json_schema};
use super::yielding::InPieces;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The MCAP writer and its path (for error messages).
pub struct McapFile {
    writer: mcap::Writer<BufWriter<InPieces<File>>>,
    path: PathBuf,
}

impl std::fmt::Debug for McapFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFile").field("path", &self.path).finish_non_exhaustive()
    }
}

/// Target size of an MCAP chunk: closed in tens of µs.
const CHUNK_BYTES: u64 = 64 * 1024;

impl McapFile {
    /// Creates (or truncates) the file.
    pub fn create(path: &Path) -> Result<Self, RecorderError> {
        let file =
            File::create(path).map_err(|source| RecorderError::Io { path: path.to_path_buf(), source })?;
        // Chunked, indexed, no compression (this build has neither zstd nor lz4). Small chunks:
        // closing one (its CRC and index) is a stretch of work without a yield.
        let writer = mcap::WriteOptions::new()
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(InPieces(file)))
            .map_err(|source| RecorderError::Mcap { path: path.to_path_buf(), source })?;
        Ok(Self { writer, path: path.to_path_buf() })
    }

    fn error(&self, source: mcap::McapError) -> RecorderError {
        RecorderError::Mcap { path: self.path.clone(), source }
    }

    /// Adds the channel `topic` carrying `T`, its schema built from the first sample.
    pub fn add_channel<T: Recorded>(&mut self, topic: &str, first: &T) -> Result<u16, RecorderError> {
        let schema = serde_json::to_vec(&json_schema(first)).expect("a JSON value always serializes");
        let schema_id =
            self.writer.add_schema(T::SCHEMA, "jsonschema", &schema).map_err(|e| self.error(e))?;
        self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(|e| self.error(e))
    }

    /// Appends one message.
    pub fn write(&mut self, header: &MessageHeader, payload: &[u8]) -> Result<(), RecorderError> {
        self.writer.write_to_known_channel(header, payload).map_err(|e| self.error(e))
    }

    /// Closes the current chunk and pushes it to the file: a reader (or `mcap recover`) sees
    /// every message written so far even if the file is never finished.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.writer.flush().map_err(|e| self.error(e))
    }

    /// Writes the summary section and footer (channel list, statistics, indexes).
    pub fn finish(&mut self) -> Result<(), RecorderError> {
        self.writer.finish().map(drop).map_err(|e| self.error(e))
    }
}
