//! The recorded messages described once, field by field: the CSV header and rows, the MCAP JSON
//! messages and their JSON schemas are all rendered from the same [`Recorded::visit`].

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{Map, Value, json};
use std::fmt::{Debug, Write as _};
use std::io::Write as _;
use xneck_runtime::messages::{FlexibleLoadState, JointState, Reference, TensionCommand, ToolPoseCommand};
use xneck_runtime::services::RunServices;

/// How the elements of an array field are named in CSV columns (`<field>_<suffix>`).
#[derive(Debug, Clone, Copy)]
pub enum Suffixes {
    /// Joint arrays: 1, 2, … (the paper's α₁, α₂, …).
    Joint,
    /// Fixed names, e.g. `["l", "r"]` or `["x", "y", "z"]`.
    Named(&'static [&'static str]),
}

/// One field's value as the visitor sees it.
#[derive(Debug, Clone, Copy)]
pub enum FieldValue<'a> {
    /// Counters, flags, stamps.
    Integer(u64),
    /// A scalar measurement.
    Number(f64),
    /// An array; joint arrays are already cut to the active joints.
    Numbers(&'a [f64], Suffixes),
}

/// Receives the fields of a message in declaration order.
pub trait FieldSink {
    /// One field.
    fn field(&mut self, name: &str, value: FieldValue<'_>);
}

/// A payload the recorder subscribes to and writes out.
pub trait Recorded: Debug + Copy + ZeroCopySend + 'static {
    /// File stem and stream key in `summary.json`.
    const STREAM: &'static str;
    /// Schema name in the MCAP file.
    const SCHEMA: &'static str;
    /// The run's service carrying this payload.
    fn service(run: &RunServices) -> String;
    /// Sequence number (0 first for each publisher life).
    fn seq(&self) -> u64;
    /// The publisher's monotonic stamp, for payloads that carry one.
    fn publish_stamp_ns(&self) -> Option<u64> {
        None
    }
    /// Active joints, for payloads with joint arrays (the CSV width is fixed by the first sample).
    fn joints(&self) -> usize {
        0
    }
    /// Every field, joint arrays cut to `joints` entries.
    fn visit(&self, joints: usize, sink: &mut impl FieldSink);
}

/// Bounds a joint count taken from a message to the array size.
fn active(joints: usize) -> usize {
    joints.min(xneck_common::MAX_JOINTS)
}

/// The part of a [`Recorded`] impl that only names things: stream, schema, service, seq field.
macro_rules! identity {
    ($stream:literal, $schema:literal, $service:ident) => {
        const STREAM: &'static str = $stream;
        const SCHEMA: &'static str = $schema;
        fn service(run: &RunServices) -> String {
            run.$service()
        }
        fn seq(&self) -> u64 {
            self.seq
        }
    };
}

const LEFT_RIGHT: Suffixes = Suffixes::Named(&["l", "r"]);
const XYZ: Suffixes = Suffixes::Named(&["x", "y", "z"]);

impl Recorded for JointState {
    identity!("joint_state", "xneck.JointState", joint_state);
    fn publish_stamp_ns(&self) -> Option<u64> {
        Some(self.publish_stamp_ns)
    }
    fn joints(&self) -> usize {
        active(self.joints as usize)
    }
    fn visit(&self, joints: usize, sink: &mut impl FieldSink) {
        let n = active(joints);
        sink.field("seq", FieldValue::Integer(self.seq));
        sink.field("sim_time_s", FieldValue::Number(self.sim_time_s));
        sink.field("publish_stamp_ns", FieldValue::Integer(self.publish_stamp_ns));
        sink.field("answer_received_ns", FieldValue::Integer(self.answer_received_ns));
        sink.field("joints", FieldValue::Integer(self.joints.into()));
        sink.field("flags", FieldValue::Integer(self.flags.into()));
        sink.field("alpha_rad", FieldValue::Numbers(&self.alpha_rad[..n], Suffixes::Joint));
        sink.field("alpha_dot_rad_s", FieldValue::Numbers(&self.alpha_dot_rad_s[..n], Suffixes::Joint));
        sink.field("tension_n", FieldValue::Numbers(&self.tension_n, LEFT_RIGHT));
    }
}

impl Recorded for TensionCommand {
    identity!("tension_command", "xneck.TensionCommand", tension_command);
    fn publish_stamp_ns(&self) -> Option<u64> {
        Some(self.publish_stamp_ns)
    }
    fn visit(&self, _joints: usize, sink: &mut impl FieldSink) {
        sink.field("seq", FieldValue::Integer(self.seq));
        sink.field("state_seq", FieldValue::Integer(self.state_seq));
        sink.field("state_stamp_ns", FieldValue::Integer(self.state_stamp_ns));
        sink.field("publish_stamp_ns", FieldValue::Integer(self.publish_stamp_ns));
        sink.field("tension_n", FieldValue::Numbers(&self.tension_n, LEFT_RIGHT));
        sink.field("q_rad", FieldValue::Number(self.q_rad));
        sink.field("q_d_rad", FieldValue::Number(self.q_d_rad));
        sink.field("flags", FieldValue::Integer(self.flags.into()));
    }
}

impl Recorded for Reference {
    identity!("reference", "xneck.Reference", reference);
    fn visit(&self, _joints: usize, sink: &mut impl FieldSink) {
        sink.field("seq", FieldValue::Integer(self.seq));
        sink.field("time_s", FieldValue::Number(self.time_s));
        sink.field("publish_stamp_ns", FieldValue::Integer(self.publish_stamp_ns));
        sink.field("q_d", FieldValue::Number(self.q_d));
        sink.field("q_d_dot", FieldValue::Number(self.q_d_dot));
        sink.field("q_d_dd", FieldValue::Number(self.q_d_dd));
        sink.field("y_d", FieldValue::Number(self.y_d));
        sink.field("flags", FieldValue::Integer(self.flags.into()));
    }
}

impl Recorded for ToolPoseCommand {
    identity!("tool_pose", "xneck.ToolPoseCommand", tool_pose);
    fn visit(&self, _joints: usize, sink: &mut impl FieldSink) {
        sink.field("seq", FieldValue::Integer(self.seq));
        sink.field("time_s", FieldValue::Number(self.time_s));
        sink.field("position_m", FieldValue::Numbers(&self.position_m, XYZ));
        sink.field("orientation_rad", FieldValue::Numbers(&self.orientation_rad, XYZ));
    }
}

impl Recorded for FlexibleLoadState {
    identity!("flexible_state", "xneck.FlexibleLoadState", flexible_state);
    fn publish_stamp_ns(&self) -> Option<u64> {
        Some(self.publish_stamp_ns)
    }
    fn visit(&self, _joints: usize, sink: &mut impl FieldSink) {
        sink.field("seq", FieldValue::Integer(self.seq));
        sink.field("sim_time_s", FieldValue::Number(self.sim_time_s));
        sink.field("publish_stamp_ns", FieldValue::Integer(self.publish_stamp_ns));
        sink.field("tool_position_m", FieldValue::Numbers(&self.tool_position_m, XYZ));
        sink.field("tool_orientation_rad", FieldValue::Numbers(&self.tool_orientation_rad, XYZ));
        sink.field("tip_position_m", FieldValue::Numbers(&self.tip_position_m, XYZ));
        sink.field("deflection_m", FieldValue::Numbers(&self.deflection_m, Suffixes::Named(&["u", "v"])));
    }
}

/// CSV column names: one per scalar, `<field>_<suffix>` per array element.
pub fn csv_header<T: Recorded>(sample: &T, joints: usize) -> Vec<String> {
    struct Header(Vec<String>);
    impl FieldSink for Header {
        fn field(&mut self, name: &str, value: FieldValue<'_>) {
            match value {
                FieldValue::Integer(_) | FieldValue::Number(_) => self.0.push(name.to_string()),
                FieldValue::Numbers(values, Suffixes::Joint) => {
                    self.0.extend((1..=values.len()).map(|i| format!("{name}_{i}")))
                }
                FieldValue::Numbers(_, Suffixes::Named(suffixes)) => {
                    self.0.extend(suffixes.iter().map(|s| format!("{name}_{s}")))
                }
            }
        }
    }
    let mut header = Header(Vec::new());
    sample.visit(joints, &mut header);
    header.0
}

/// Writes one CSV record; `text` is a reused formatting buffer.
pub fn write_csv_row<T: Recorded, W: std::io::Write>(
    writer: &mut csv::Writer<W>,
    text: &mut String,
    sample: &T,
    joints: usize,
) -> csv::Result<()> {
    struct Row<'w, W: std::io::Write> {
        writer: &'w mut csv::Writer<W>,
        text: &'w mut String,
        result: csv::Result<()>,
    }
    impl<W: std::io::Write> Row<'_, W> {
        fn cell(&mut self, value: impl std::fmt::Display) {
            if self.result.is_ok() {
                self.text.clear();
                // Display of f64 is the shortest text that parses back to the same bits.
                let _ = write!(self.text, "{value}");
                self.result = self.writer.write_field(self.text.as_bytes());
            }
        }
    }
    impl<W: std::io::Write> FieldSink for Row<'_, W> {
        fn field(&mut self, _name: &str, value: FieldValue<'_>) {
            match value {
                FieldValue::Integer(v) => self.cell(v),
                FieldValue::Number(v) => self.cell(v),
                FieldValue::Numbers(values, _) => values.iter().for_each(|v| self.cell(v)),
            }
        }
    }
    let mut row = Row { writer, text, result: Ok(()) };
    sample.visit(joints, &mut row);
    row.result?;
    writer.write_record(None::<&[u8]>)
}

/// Writes the message as a JSON object into `out` (cleared first; non-finite numbers become
/// `null`). Straight to bytes, allocating nothing once `out` has grown: the recorder writes one
/// per sample, 30 000 a second at 10 kHz, on the cores the loop runs on.
pub fn write_json<T: Recorded>(sample: &T, out: &mut Vec<u8>) {
    struct Object<'a> {
        out: &'a mut Vec<u8>,
        first: bool,
    }
    impl Object<'_> {
        fn number(&mut self, v: f64) {
            // Debug of f64 is the shortest text that parses back to the same bits, with an
            // exponent for very large or small magnitudes: valid JSON for every finite value.
            if v.is_finite() {
                let _ = write!(self.out, "{v:?}");
            } else {
                self.out.extend_from_slice(b"null");
            }
        }
    }
    impl FieldSink for Object<'_> {
        fn field(&mut self, name: &str, value: FieldValue<'_>) {
            debug_assert!(name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'), "{name}");
            self.out.extend_from_slice(if self.first { b"{\"" } else { b",\"" });
            self.first = false;
            self.out.extend_from_slice(name.as_bytes());
            self.out.extend_from_slice(b"\":");
            match value {
                FieldValue::Integer(v) => {
                    let _ = write!(self.out, "{v}");
                }
                FieldValue::Number(v) => self.number(v),
                FieldValue::Numbers(values, _) => {
                    self.out.push(b'[');
                    for (i, v) in values.iter().enumerate() {
                        if i > 0 {
                            self.out.push(b',');
                        }
                        self.number(*v);
                    }
                    self.out.push(b']');
                }
            }
        }
    }
    out.clear();
    let mut object = Object { out, first: true };
    sample.visit(sample.joints(), &mut object);
    if object.first {
        object.out.push(b'{');
    }
    object.out.push(b'}');
}

/// A JSON schema (draft 2020-12) of the payload, built from a sample's fields.
pub fn json_schema<T: Recorded>(sample: &T) -> Value {
    struct Properties(Map<String, Value>);
    impl FieldSink for Properties {
        fn field(&mut self, name: &str, value: FieldValue<'_>) {
            let schema = match value {
                FieldValue::Integer(_) => json!({ "type": "integer" }),
                FieldValue::Number(_) => json!({ "type": ["number", "null"] }),
                FieldValue::Numbers(..) => {
                    json!({ "type": "array", "items": { "type": ["number", "null"] } })
                }
            };
            self.0.insert(name.to_string(), schema);
        }
    }
    let mut properties = Properties(Map::new());
    sample.visit(sample.joints(), &mut properties);
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": T::SCHEMA,
        "type": "object",
        "properties": Value::Object(properties.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json_of<T: Recorded>(sample: &T) -> Value {
        let mut bytes = Vec::new();
        write_json(sample, &mut bytes);
        serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&bytes)))
    }

    #[test]
    fn json_messages_parse_back_to_the_same_bits_with_null_for_non_finite_numbers() {
        let awkward = [0.1 + 0.2, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 1e16, 123456.75, -1e-7];
        let mut out = Vec::new();
        for (i, &a) in awkward.iter().enumerate() {
            let b = awkward[(i + 3) % awkward.len()];
            let sample = JointState::new(u64::MAX - i as u64, a, &[b, f64::NAN], &[f64::INFINITY, a], [b, a]);
            write_json(&sample, &mut out);
            let json: Value = serde_json::from_slice(&out).unwrap();
            let bits = |v: &Value| v.as_f64().map(f64::to_bits);
            assert_eq!(json["seq"].as_u64(), Some(u64::MAX - i as u64));
            assert_eq!(bits(&json["sim_time_s"]), Some(a.to_bits()), "{}", String::from_utf8_lossy(&out));
            assert_eq!(bits(&json["alpha_rad"][0]), Some(b.to_bits()));
            assert_eq!((&json["alpha_rad"][1], &json["alpha_dot_rad_s"][0]), (&Value::Null, &Value::Null));
            assert_eq!(bits(&json["tension_n"][1]), Some(a.to_bits()));
        }
    }

    fn state() -> JointState {
        JointState::new(7, 0.25, &[0.1, -0.2], &[1.5, 2.5], [20.0, 10.0])
    }

    #[test]
    fn joint_arrays_are_cut_to_the_active_joints() {
        let header = csv_header(&state(), 2);
        assert_eq!(
            header,
            [
                "seq",
                "sim_time_s",
                "publish_stamp_ns",
                "answer_received_ns",
                "joints",
                "flags",
                "alpha_rad_1",
                "alpha_rad_2",
                "alpha_dot_rad_s_1",
                "alpha_dot_rad_s_2",
                "tension_n_l",
                "tension_n_r"
            ]
        );
        let json = json_of(&state());
        assert_eq!(json["alpha_rad"], json!([0.1, -0.2]));
        assert_eq!(json["seq"], json!(7));
    }

    #[test]
    fn csv_rows_match_the_header_and_round_trip_floats() {
        let mut writer = csv::Writer::from_writer(Vec::new());
        let mut text = String::new();
        let sample = JointState::new(3, 0.1 + 0.2, &[1.0 / 3.0], &[0.0], [1e-300, 5.0]);
        write_csv_row(&mut writer, &mut text, &sample, 1).unwrap();
        let bytes = writer.into_inner().unwrap();
        let line = String::from_utf8(bytes).unwrap();
        let cells: Vec<&str> = line.trim_end().split(',').collect();
        assert_eq!(cells.len(), csv_header(&sample, 1).len());
        assert_eq!(cells[1].parse::<f64>().unwrap(), 0.1 + 0.2);
        assert_eq!(cells[6].parse::<f64>().unwrap(), 1.0 / 3.0);
    }

    #[test]
    fn schema_lists_every_json_property() {
        let sample = FlexibleLoadState {
            seq: 0,
            sim_time_s: 0.0,
            publish_stamp_ns: 0,
            tool_position_m: [0.0; 3],
            tool_orientation_rad: [0.0; 3],
            tip_position_m: [0.0; 3],
            deflection_m: [0.0; 2],
        };
        let schema = json_schema(&sample);
        let message = json_of(&sample);
        let properties = schema["properties"].as_object().unwrap();
        let keys: Vec<_> = message.as_object().unwrap().keys().collect();
        assert_eq!(properties.keys().collect::<Vec<_>>(), keys);
    }
}
