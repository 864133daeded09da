//! A record to fit: sample times, measured joint angles, recorded tensions.
//!
//! Row k holds α at t_k and the tension applied over (t_{k−1}, t_k]; row 0 holds the initial
//! tension, in whose static equilibrium the arm rests at t_0 (what `xneck-plant`'s `run` records
//! in `joint_state.csv`).

use crate::error::IdentifyError;
use std::path::{Path, PathBuf};
use xneck_common::TendonVector;

/// The file a run directory's record is read from.
pub const JOINT_STATE_CSV: &str = "joint_state.csv";

/// A record: per sample the time, the angles and the tensions.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Number of joints (the `alpha_rad_i` columns).
    pub joints: usize,
    /// Sample times (s), increasing.
    pub time_s: Vec<f64>,
    /// Angles (rad), `joints` per sample, sample after sample.
    pub alpha_rad: Vec<f64>,
    /// Tensions [f_L, f_R] (N) per sample.
    pub tension_n: Vec<TendonVector>,
}

impl Record {
    /// Reads a run directory (its `joint_state.csv`) or a CSV file with `time_s` (or
    /// `sim_time_s`), `alpha_rad_1..N`, `tension_n_l` and `tension_n_r`.
    pub fn from_path(path: &Path) -> Result<Self, IdentifyError> {
        let file = if path.is_dir() { path.join(JOINT_STATE_CSV) } else { path.to_path_buf() };
        let text = std::fs::read_to_string(&file)
            .map_err(|source| IdentifyError::Io { path: file.clone(), source })?;
        Self::from_csv(&text, &file)
    }

    /// Parses CSV text; `path` names the file in errors.
    pub fn from_csv(text: &str, path: &Path) -> Result<Self, IdentifyError> {
        let malformed = |message: String| IdentifyError::Csv { path: path.to_path_buf(), message };
        let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
        let headers = reader.headers().map_err(|e| malformed(e.to_string()))?.clone();
        let column = |name: &str| headers.iter().position(|h| h == name);
        let missing =
            |name: &str| IdentifyError::MissingColumn { column: name.to_string(), path: path.to_path_buf() };
        let time = column("time_s").or_else(|| column("sim_time_s")).ok_or_else(|| missing("time_s"))?;
        let joints = (1..).take_while(|i| column(&format!("alpha_rad_{i}")).is_some()).count();
        if joints == 0 {
            return Err(missing("alpha_rad_1"));
        }
        let alpha: Vec<usize> = (1..=joints).filter_map(|i| column(&format!("alpha_rad_{i}"))).collect();
        let left = column("tension_n_l").ok_or_else(|| missing("tension_n_l"))?;
        let right = column("tension_n_r").ok_or_else(|| missing("tension_n_r"))?;
        let mut record = Self { joints, time_s: vec![], alpha_rad: vec![], tension_n: vec![] };
        for (row, result) in reader.records().enumerate() {
            let fields = result.map_err(|e| malformed(e.to_string()))?;
            let number = |i: usize| -> Result<f64, IdentifyError> {
                let text = fields.get(i).unwrap_or("");
                text.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                    malformed(format!("row {}: `{}` = {text:?} is no finite number", row + 1, &headers[i]))
                })
            };
            record.time_s.push(number(time)?);
            for &i in &alpha {
                record.alpha_rad.push(number(i)?);
            }
            record.tension_n.push(TendonVector::new(number(left)?, number(right)?));
        }
        Ok(record)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Angle `joint` (from 0) of sample `k` (rad).
    pub fn alpha(&self, k: usize, joint: usize) -> f64 {
        self.alpha_rad[k * self.joints + joint]
    }

    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        match (self.time_s.first(), self.time_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// The record as CSV (`time_s,alpha_rad_1..N,tension_n_l,tension_n_r`), which
    /// [`Record::from_csv`] reads back exactly.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("time_s");
        for i in 1..=self.joints {
            out += &format!(",alpha_rad_{i}");
        }
        out += ",tension_n_l,tension_n_r\n";
        for k in 0..self.len() {
            out += &format!("{:?}", self.time_s[k]);
            for j in 0..self.joints {
                out += &format!(",{:?}", self.alpha(k, j));
            }
            out += &format!(",{:?},{:?}\n", self.tension_n[k][0], self.tension_n[k][1]);
        }
        out
    }

    /// Where a run directory's record would be, for messages.
    pub fn file_of(path: &Path) -> PathBuf {
        if path.is_dir() { path.join(JOINT_STATE_CSV) } else { path.to_path_buf() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_joint_state_csv_and_a_plain_one() {
        let run = "seq,sim_time_s,publish_stamp_ns,answer_received_ns,joints,flags,alpha_rad_1,alpha_rad_2,\
                   alpha_dot_rad_s_1,alpha_dot_rad_s_2,tension_n_l,tension_n_r\n\
                   0,0.0,1,0,2,0,0.0,0.0,0.0,0.0,10,10\n1,0.001,2,3,2,0,0.001,0.002,0.5,0.6,20,10\n";
        let r = Record::from_csv(run, Path::new("run.csv")).unwrap();
        assert_eq!(r.joints, 2);
        assert_eq!(r.time_s, vec![0.0, 0.001]);
        assert_eq!(r.alpha(1, 1), 0.002);
        assert_eq!(r.tension_n[1], TendonVector::new(20.0, 10.0));
        let back = Record::from_csv(&r.to_csv(), Path::new("plain.csv")).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn a_missing_column_is_named_with_its_file() {
        let e =
            Record::from_csv("time_s,alpha_rad_1,tension_n_l\n0,0,10\n", Path::new("x/y.csv")).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, IdentifyError::MissingColumn { .. }), "{text}");
        assert!(text.contains("tension_n_r") && text.contains("x/y.csv"), "{text}");
        let e = Record::from_csv("t,alpha_rad_1\n", Path::new("z.csv")).unwrap_err().to_string();
        assert!(e.contains("`time_s`"), "{e}");
        let e =
            Record::from_csv("time_s,tension_n_l,tension_n_r\n", Path::new("z.csv")).unwrap_err().to_string();
        assert!(e.contains("alpha_rad_1"), "{e}");
        let e = Record::from_csv("time_s,alpha_rad_1,tension_n_l,tension_n_r\n0,x,1,1\n", Path::new("z.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("row 1") && e.contains("alpha_rad_1"), "{e}");
    }
}
