//! TensorBoard event files: a run's metrics (`metrics.csv`'s columns, `eval.csv`'s) as scalars
//! by episode, and an experiment's hyperparameters (its variant's flags, the seed) as the
//! `hparams` plugin's session start, so that an experiment's runs line up in TensorBoard's
//! scalar and hparams views (`tensorboard --logdir OUT`).
//!
//! The format, written by hand (no crate for it is maintained and small): a file of TFRecords,
//! each `u64 length, u32 masked CRC-32C of the length, the bytes, u32 masked CRC-32C of them`,
//! whose bytes are `tensorflow.Event` protocol buffers (`tensorboard/compat/proto/event.proto`,
//! `summary.proto`; `tensorboard/plugins/hparams/plugin_data.proto` for the hyperparameters).
//!
//! The scalars are a view of the CSV files: a run that resumes writes them again from its rows
//! (which drop the episodes past its checkpoint) into a new file, so TensorBoard shows what the
//! CSV files hold.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::checkpoint::write_atomic;
use crate::error::{Error, Result};

/// The folder of a run's event files.
pub const TENSORBOARD_DIR: &str = "tensorboard";
/// The hyperparameters' file in it (read first: its name sorts before the scalars').
const HPARAMS_FILE: &str = "events.out.tfevents.0000000000.hparams";

/// CRC-32C (Castagnoli), as TFRecord frames use.
fn crc32c(bytes: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, entry) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    0x82F6_3B78 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *entry = c;
        }
        t
    });
    !bytes.iter().fold(!0u32, |c, &b| {
        table[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8)
    })
}

/// TFRecord's masked CRC.
fn masked(crc: u32) -> u32 {
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord holding `data`.
fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked(crc32c(&len)).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked(crc32c(data)).to_le_bytes());
    r
}

/// Protocol-buffer fields, written in field order.
#[derive(Default)]
struct Message(Vec<u8>);

impl Message {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }
    fn key(&mut self, field: u32, wire: u8) {
        self.varint(((field as u64) << 3) | wire as u64);
    }
    fn uint(mut self, field: u32, v: u64) -> Self {
        self.key(field, 0);
        self.varint(v);
        self
    }
    fn double(mut self, field: u32, v: f64) -> Self {
        self.key(field, 1);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn float(mut self, field: u32, v: f32) -> Self {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn bytes(mut self, field: u32, v: &[u8]) -> Self {
        self.key(field, 2);
        self.varint(v.len() as u64);
        self.0.extend_from_slice(v);
        self
    }
    fn message(self, field: u32, m: Message) -> Self {
        self.bytes(field, &m.0)
    }
}

/// `Event { wall_time, step, file_version }`: the first record of every file.
fn file_version(wall_time: f64) -> Vec<u8> {
    Message::default()
        .double(1, wall_time)
        .bytes(3, b"brain.Event:2")
        .0
}

/// `Event { wall_time, step: 0, session_log { status: START } }`: TensorBoard drops what it read
/// of the run at steps from 0 on (all of it) and reads this file's rows instead.
fn restart(wall_time: f64) -> Vec<u8> {
    Message::default()
        .double(1, wall_time)
        .uint(2, 0)
        .message(6, Message::default().uint(1, 1))
        .0
}

/// `Event { wall_time, step, summary { value { tag, simple_value } ... } }`.
fn scalars(wall_time: f64, step: u64, values: &[(String, f32)]) -> Vec<u8> {
    let mut summary = Message::default();
    for (tag, v) in values {
        let value = Message::default().bytes(1, tag.as_bytes()).float(2, *v);
        summary = summary.message(1, value);
    }
    Message::default()
        .double(1, wall_time)
        .uint(2, step)
        .message(5, summary)
        .0
}

/// A hyperparameter's value (`google.protobuf.Value`).
#[derive(Clone, Debug, PartialEq)]
pub enum HParam {
    /// A number (a float hyperparameter).
    Number(f64),
    /// Text (a choice, or a flag's value as given).
    Text(String),
}

/// `Event { summary { value { tag: "_hparams_/session_start_info", metadata { plugin_data {
/// plugin_name: "hparams", content: HParamsPluginData { version: 0, session_start_info {
/// hparams: {...}, group_name, start_time_secs } } } } } } }`, as TensorBoard's
/// `hparams.summary_v2` writes it.
fn session_start(wall_time: f64, group: &str, hparams: &[(String, HParam)]) -> Vec<u8> {
    let mut info = Message::default();
    for (name, value) in hparams {
        let v = match value {
            HParam::Number(x) => Message::default().double(2, *x),
            HParam::Text(s) => Message::default().bytes(3, s.as_bytes()),
        };
        let entry = Message::default().bytes(1, name.as_bytes()).message(2, v);
        info = info.message(1, entry);
    }
    let info = info.bytes(4, group.as_bytes()).double(5, wall_time);
    let content = Message::default().uint(1, 0).message(3, info);
    let plugin = Message::default().bytes(1, b"hparams").bytes(2, &content.0);
    let metadata = Message::default().message(1, plugin);
    let value = Message::default()
        .bytes(1, b"_hparams_/session_start_info")
        .message(9, metadata);
    let summary = Message::default().message(1, value);
    Message::default()
        .double(1, wall_time)
        .message(5, summary)
        .0
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Writes the hyperparameters of the run in `run_dir` (a session of the `hparams` plugin,
/// grouped under `group`), unless it has them already.
pub fn write_hparams(run_dir: &Path, group: &str, hparams: &[(String, HParam)]) -> Result<()> {
    let dir = run_dir.join(TENSORBOARD_DIR);
    let path = dir.join(HPARAMS_FILE);
    if path.is_file() {
        return Ok(());
    }
    fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let t = now();
    let mut bytes = record(&file_version(t));
    bytes.extend(record(&session_start(t, group, hparams)));
    write_atomic(&path, &bytes)
}

/// The scalars of a row: every number (and yes/no) column but `episode`, by its column name.
pub fn row_scalars<T: Serialize>(row: &T, rename: impl Fn(&str) -> String) -> Vec<(String, f32)> {
    let Ok(serde_json::Value::Object(map)) = serde_json::to_value(row) else {
        return Vec::new();
    };
    map.iter()
        .filter(|(name, _)| name.as_str() != "episode")
        .filter_map(|(name, v)| {
            let x = match v {
                serde_json::Value::Number(n) => n.as_f64()?,
                serde_json::Value::Bool(b) => f64::from(u8::from(*b)),
                _ => return None,
            };
            Some((rename(name), x as f32))
        })
        .collect()
}

/// A run's scalars file, appended to as episodes end.
pub struct EventFile {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EventFile {
    /// Starts the run's scalars afresh in `run_dir/tensorboard/` (the earlier files of its
    /// scalars deleted: `rows` are everything they held that still counts): a new file, named by
    /// the time, holding `rows` (episode, scalars).
    pub fn rewrite(run_dir: &Path, rows: &[(u64, Vec<(String, f32)>)]) -> Result<EventFile> {
        let dir = run_dir.join(TENSORBOARD_DIR);
        fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let t = now();
        let mut name = format!("events.out.tfevents.{:010}.scalars", t as u64);
        let mut k = 1;
        while dir.join(&name).exists() {
            name = format!("events.out.tfevents.{:010}.scalars.{k}", t as u64);
            k += 1;
        }
        let path = dir.join(&name);
        let mut bytes = record(&file_version(t));
        bytes.extend(record(&restart(t)));
        for (step, values) in rows {
            bytes.extend(record(&scalars(t, *step, values)));
        }
        write_atomic(&path, &bytes)?;
        for entry in fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let p = entry.map_err(|e| Error::io(&dir, e))?.path();
            let old = p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n.starts_with("events.out.tfevents.") && n.contains(".scalars") && n != name
            });
            if old {
                fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            }
        }
        let file = fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        Ok(EventFile {
            path,
            out: BufWriter::new(file),
        })
    }

    /// Appends the scalars of one episode.
    pub fn write(&mut self, step: u64, values: &[(String, f32)]) -> Result<()> {
        self.out
            .write_all(&record(&scalars(now(), step, values)))
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Pushes the buffered records to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_is_castagnolis() {
        // RFC 3720's check value, and TFRecord's masked CRC of an empty record's length.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
    }

    #[test]
    fn a_varint_has_seven_bits_a_byte() {
        let mut m = Message::default();
        m.varint(300);
        assert_eq!(m.0, [0xac, 0x02]);
    }
}
