//! One recorded stream: its subscriber, its CSV file, its MCAP channel and its sequence log.

use super::RecorderError;
use super::fields::{Recorded, csv_header, write_csv_row, write_json};
use super::mcap_file::McapFile;
use super::sequence::SequenceLog;
use super::yielding::{InPieces, give_way};
use mcap::records::MessageHeader;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;
use xneck_runtime::ipc::{Inlet, RunNode, monotonic_ns};
use xneck_runtime::services::{RECORDER_BUFFER, RunServices};

/// Files and channel of a stream, opened at its first sample (a stream that never publishes
/// leaves no empty file, and the CSV width follows the first sample's joint count).
#[derive(Debug)]
struct Opened {
    csv: csv::Writer<BufWriter<InPieces<File>>>,
    joints: usize,
    channel: u16,
}

/// Subscriber and outputs of the payload `T`.
#[derive(Debug)]
pub struct StreamRecorder<T: Recorded> {
    inlet: Inlet<T>,
    topic: String,
    csv_path: PathBuf,
    opened: Option<Opened>,
    sequence: SequenceLog,
}

/// What the streams share: the run's MCAP file and reused buffers.
#[derive(Debug)]
pub struct Sinks<'a> {
    /// The run's MCAP file.
    pub mcap: &'a mut McapFile,
    /// CSV cells are formatted here.
    pub text: &'a mut String,
    /// MCAP messages are written here.
    pub json: &'a mut Vec<u8>,
}

impl<T: Recorded> StreamRecorder<T> {
    /// Subscribes to `T`'s service of `run` (polled every `every`: no writer wakes the
    /// recorder); the CSV goes to `out_dir/<stream>.csv`.
    pub fn subscribe(
        node: &RunNode,
        run: &RunServices,
        out_dir: &Path,
        every: Duration,
    ) -> Result<Self, RecorderError> {
        let topic = T::service(run);
        Ok(Self {
            inlet: node.polled_inlet::<T>(&topic, RECORDER_BUFFER, every)?,
            topic,
            csv_path: out_dir.join(format!("{}.csv", T::STREAM)),
            opened: None,
            sequence: SequenceLog::default(),
        })
    }

    /// Records every waiting sample; `on_sample` sees each with its arrival stamp.
    pub fn drain(
        &mut self,
        sinks: &mut Sinks<'_>,
        mut on_sample: impl FnMut(&T, u64),
    ) -> Result<u64, RecorderError> {
        let mut count = 0;
        while let Some(sample) = self.inlet.try_receive()? {
            self.record(sinks, &sample, &mut on_sample)?;
            count += 1;
            give_way();
        }
        Ok(count)
    }

    fn record(
        &mut self,
        sinks: &mut Sinks<'_>,
        sample: &T,
        on_sample: &mut impl FnMut(&T, u64),
    ) -> Result<(), RecorderError> {
        let arrival_ns = monotonic_ns();
        if let Some([from, to]) = self.sequence.record(sample.seq()) {
            tracing::warn!(topic = %self.topic, from, to, missing = to - from + 1, "record gap");
        }
        on_sample(sample, arrival_ns);
        let opened = match &mut self.opened {
            Some(opened) => opened,
            None => self.opened.insert(self.open(sinks, sample)?),
        };
        let csv_error = |source| RecorderError::Csv { path: self.csv_path.clone(), source };
        write_csv_row(&mut opened.csv, sinks.text, sample, opened.joints).map_err(csv_error)?;
        let header = MessageHeader {
            channel_id: opened.channel,
            // MCAP's per-message number is 32 bits; the full seq is in the payload.
            sequence: sample.seq() as u32,
            log_time: arrival_ns,
            publish_time: sample.publish_stamp_ns().unwrap_or(arrival_ns),
        };
        write_json(sample, sinks.json);
        sinks.mcap.write(&header, sinks.json)
    }

    fn open(&self, sinks: &mut Sinks<'_>, first: &T) -> Result<Opened, RecorderError> {
        let joints = first.joints();
        let file = File::create(&self.csv_path)
            .map_err(|source| RecorderError::Io { path: self.csv_path.clone(), source })?;
        let mut csv = csv::Writer::from_writer(BufWriter::new(InPieces(file)));
        csv.write_record(csv_header(first, joints))
            .map_err(|source| RecorderError::Csv { path: self.csv_path.clone(), source })?;
        let channel = sinks.mcap.add_channel(&self.topic, first)?;
        Ok(Opened { csv, joints, channel })
    }

    /// Pushes buffered CSV rows to the file (the OS keeps them if any process dies later).
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        match &mut self.opened {
            Some(opened) => {
                opened.csv.flush().map_err(|source| RecorderError::Io { path: self.csv_path.clone(), source })
            }
            None => Ok(()),
        }
    }

    /// The iceoryx2 service name (the MCAP topic has a leading `/`).
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The CSV file, if the stream has published.
    pub fn csv_path(&self) -> Option<&Path> {
        self.opened.as_ref().map(|_| self.csv_path.as_path())
    }

    /// Sequence accounting so far.
    pub fn sequence(&self) -> &SequenceLog {
        &self.sequence
    }
}
