//! An MCAP file of the record, uncompressed: the run's `run.mcap` (one JSON channel with a JSON
//! schema per stream, what Foxglove Studio reads without a plugin) and the ROS 2 bag's file
//! (profile `ros2`, CDR channels, `ros2::Bag`).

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

/// A channel's schema: its name, encoding and text.
#[derive(Debug, Clone, Copy)]
pub struct Schema<'a> {
    /// The schema's name (a type name).
    pub name: &'a str,
    /// `jsonschema`, `ros2msg`, …
    pub encoding: &'a str,
    /// The schema itself.
    pub data: &'a [u8],
}

/// Target size of an MCAP chunk: closed in tens of µs.
const CHUNK_BYTES: u64 = 64 * 1024;

impl McapFile {
    /// Creates (or truncates) the file; `profile` is the MCAP header's (empty: none).
    pub fn create(path: &Path, profile: &str) -> Result<Self, RecorderError> {
        let file =
            File::create(path).map_err(|source| RecorderError::Io { path: path.to_path_buf(), source })?;
        // Chunked, indexed, no compression (this build has neither zstd nor lz4). Small chunks:
        // closing one (its CRC and index) is a stretch of work without a yield.
        let writer = mcap::WriteOptions::new()
            .chunk_size(Some(CHUNK_BYTES))
            .profile(profile)
            .create(BufWriter::new(InPieces(file)))
            .map_err(|source| RecorderError::Mcap { path: path.to_path_buf(), source })?;
        Ok(Self { writer, path: path.to_path_buf() })
    }

    fn error(&self, source: mcap::McapError) -> RecorderError {
        RecorderError::Mcap { path: self.path.clone(), source }
    }

    /// Adds the JSON channel of the service `service` carrying `T`, its schema built from the
    /// first sample; the topic is the service name with a leading `/` (Foxglove's convention).
    pub fn add_channel<T: Recorded>(&mut self, service: &str, first: &T) -> Result<u16, RecorderError> {
        let schema = serde_json::to_vec(&json_schema(first)).expect("a JSON value always serializes");
        let schema = Schema { name: T::SCHEMA, encoding: "jsonschema", data: &schema };
        self.add_typed_channel(&schema, &format!("/{service}"), "json", &BTreeMap::new())
    }

    /// Adds a channel and its schema.
    pub fn add_typed_channel(
        &mut self,
        schema: &Schema<'_>,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16, RecorderError> {
        let schema_id =
            self.writer.add_schema(schema.name, schema.encoding, schema.data).map_err(|e| self.error(e))?;
        self.writer.add_channel(schema_id, topic, message_encoding, metadata).map_err(|e| self.error(e))
    }

    /// Appends a metadata record.
    pub fn write_metadata(&mut self, metadata: &mcap::records::Metadata) -> Result<(), RecorderError> {
        self.writer.write_metadata(metadata).map_err(|e| self.error(e))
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
