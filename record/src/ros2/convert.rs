//! The ROS 2 bag of an existing record (`xneck record ros2 RUN_DIR`): its `joint_state.csv`,
//! `reference.csv` and `tool_pose.csv` read back into messages and written by the recorder's
//! own [`Bag`], so both give the same messages.

use super::Bag;
use crate::RecorderError;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use xneck_common::MAX_JOINTS;
use xneck_runtime::messages::{JointState, Reference, ToolPoseCommand};

/// What kept a record from becoming a bag.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The record has none of the streams the bag carries.
    #[error("{0}: no joint_state.csv, reference.csv or tool_pose.csv (not a run directory?)")]
    NoStreams(PathBuf),
    /// A CSV file could not be read, or a cell is not what its column holds.
    #[error("{path}{}: {detail}", line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// The line (1 = the header), where one is to blame.
        line: Option<u64>,
        /// What is wrong, naming the column.
        detail: String,
    },
    /// Writing the bag failed.
    #[error(transparent)]
    Write(#[from] RecorderError),
}

/// What [`convert`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Converted {
    /// The files, relative to the run directory.
    pub files: Vec<PathBuf>,
    /// Messages per topic (topics without any left out).
    pub messages: Vec<(&'static str, u64)>,
}

/// Writes `run_dir/ros2/` from the record in `run_dir`.
pub fn convert(run_dir: &Path) -> Result<Converted, ConvertError> {
    let csv = |stream: &str| Some(run_dir.join(format!("{stream}.csv"))).filter(|p| p.is_file());
    let (states, references, poses) = (csv("joint_state"), csv("reference"), csv("tool_pose"));
    if states.is_none() && references.is_none() && poses.is_none() {
        return Err(ConvertError::NoStreams(run_dir.to_path_buf()));
    }
    let mut bag = Bag::create(run_dir, &run_id(run_dir))?;
    if let Some(path) = states {
        let table = Table::open(&path)?;
        let joints = (1..=MAX_JOINTS).take_while(|i| table.has(&format!("alpha_rad_{i}"))).count();
        table.for_each(|row| {
            let alpha = row.numbers("alpha_rad", joints)?;
            let alpha_dot = row.numbers("alpha_dot_rad_s", joints)?;
            let mut state = JointState::new(
                row.get("seq")?,
                row.get("sim_time_s")?,
                &alpha,
                &alpha_dot,
                [row.get("tension_n_l")?, row.get("tension_n_r")?],
            );
            state.publish_stamp_ns = row.get("publish_stamp_ns")?;
            state.answer_received_ns = row.get("answer_received_ns")?;
            state.flags = row.get("flags")?;
            bag.on_state(&state);
            Ok(bag.take_error()?)
        })?;
    }
    if let Some(path) = references {
        Table::open(&path)?.for_each(|row| {
            bag.on_reference(&Reference {
                seq: row.get("seq")?,
                time_s: row.get("time_s")?,
                publish_stamp_ns: row.get("publish_stamp_ns")?,
                q_d: row.get("q_d")?,
                q_d_dot: row.get("q_d_dot")?,
                q_d_dd: row.get("q_d_dd")?,
                y_d: row.get("y_d")?,
                flags: row.get("flags")?,
                reserved: 0,
            });
            Ok(bag.take_error()?)
        })?;
    }
    if let Some(path) = poses {
        Table::open(&path)?.for_each(|row| {
            let xyz = |field: &str| -> Result<[f64; 3], ConvertError> {
                Ok([
                    row.get(&format!("{field}_x"))?,
                    row.get(&format!("{field}_y"))?,
                    row.get(&format!("{field}_z"))?,
                ])
            };
            bag.on_tool_pose(&ToolPoseCommand {
                seq: row.get("seq")?,
                time_s: row.get("time_s")?,
                position_m: xyz("position_m")?,
                orientation_rad: xyz("orientation_rad")?,
            });
            Ok(bag.take_error()?)
        })?;
    }
    let files = bag.finish()?;
    Ok(Converted { files, messages: bag.message_counts() })
}

/// The run id of `summary.json`, else the directory's name (what a run directory is named).
fn run_id(run_dir: &Path) -> String {
    std::fs::read(run_dir.join(crate::SUMMARY_FILE))
        .ok()
        .and_then(|bytes| serde_json::from_slice::<serde_json::Value>(&bytes).ok())
        .and_then(|summary| summary["run_id"].as_str().map(String::from))
        .unwrap_or_else(|| run_dir.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned()))
}

/// A CSV file of the record and its columns by name.
struct Table {
    path: PathBuf,
    reader: csv::Reader<std::fs::File>,
    columns: HashMap<String, usize>,
}

/// One row of a [`Table`].
struct Row<'a> {
    table: &'a Table,
    record: &'a csv::StringRecord,
    line: u64,
}

impl Table {
    fn open(path: &Path) -> Result<Self, ConvertError> {
        let error = |e: csv::Error| ConvertError::Csv {
            path: path.to_path_buf(),
            line: Some(1),
            detail: e.to_string(),
        };
        let mut reader = csv::Reader::from_path(path).map_err(error)?;
        let columns =
            reader.headers().map_err(error)?.iter().enumerate().map(|(i, c)| (c.to_string(), i)).collect();
        Ok(Self { path: path.to_path_buf(), reader, columns })
    }

    fn has(&self, column: &str) -> bool {
        self.columns.contains_key(column)
    }

    /// Calls `each` with every row, in order; stops at the first error.
    fn for_each(
        mut self,
        mut each: impl FnMut(&Row<'_>) -> Result<(), ConvertError>,
    ) -> Result<(), ConvertError> {
        let mut record = csv::StringRecord::new();
        let mut line = 1;
        loop {
            line += 1;
            let read = self.reader.read_record(&mut record);
            match read {
                Ok(false) => return Ok(()),
                Ok(true) => each(&Row { table: &self, record: &record, line })?,
                Err(e) => {
                    return Err(ConvertError::Csv {
                        path: self.path.clone(),
                        line: Some(line),
                        detail: e.to_string(),
                    });
                }
            }
        }
    }
}

impl Row<'_> {
    /// The cell of `column`, parsed.
    fn get<T: std::str::FromStr>(&self, column: &str) -> Result<T, ConvertError> {
        let error =
            |detail| ConvertError::Csv { path: self.table.path.clone(), line: Some(self.line), detail };
        let Some(&i) = self.table.columns.get(column) else {
            return Err(ConvertError::Csv {
                path: self.table.path.clone(),
                line: None,
                detail: format!("no column {column}"),
            });
        };
        let cell = self.record.get(i).ok_or_else(|| error(format!("{column}: the row ends before it")))?;
        cell.parse().map_err(|_| {
            error(format!(
                "{column}: '{cell}' is not a {}",
                std::any::type_name::<T>().rsplit("::").next().unwrap_or("value")
            ))
        })
    }

    /// `<field>_1` … `<field>_<n>`.
    fn numbers(&self, field: &str, n: usize) -> Result<Vec<f64>, ConvertError> {
        (1..=n).map(|i| self.get(&format!("{field}_{i}"))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_dir(name: &str, state_csv: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("xneck-convert-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("joint_state.csv"), state_csv).unwrap();
        dir
    }

    const HEADER: &str = "seq,sim_time_s,publish_stamp_ns,answer_received_ns,joints,flags,alpha_rad_1,alpha_rad_2,\
                          alpha_dot_rad_s_1,alpha_dot_rad_s_2,tension_n_l,tension_n_r\n";

    #[test]
    fn a_record_becomes_a_bag_with_every_topic_it_feeds() {
        let dir = run_dir(
            "ok",
            &format!("{HEADER}0,0,5,0,2,0,0.1,0.2,0,0,12,13\n1,0.001,6,0,2,1,0.1,0.2,0,0,12,13\n"),
        );
        let Converted { files, messages } = convert(&dir).unwrap();
        assert_eq!(files, [PathBuf::from("ros2/ros2_0.mcap"), PathBuf::from("ros2/metadata.yaml")]);
        assert_eq!(messages, [("/xneck/joint_states", 2), ("/xneck/tensions", 2), ("/diagnostics", 1)]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_cell_is_refused_naming_its_file_line_and_column() {
        let dir = run_dir("bad", &format!("{HEADER}0,0,5,0,2,0,0.1,zero,0,0,12,13\n"));
        let error = convert(&dir).unwrap_err().to_string();
        assert!(error.ends_with("joint_state.csv line 2: alpha_rad_2: 'zero' is not a f64"), "{error}");
        let dir = run_dir("missing", "seq,sim_time_s\n0,0\n");
        let error = convert(&dir).unwrap_err().to_string();
        assert!(error.ends_with("joint_state.csv: no column tension_n_l"), "{error}");
        let empty = dir.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        assert!(matches!(convert(&empty), Err(ConvertError::NoStreams(_))));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
