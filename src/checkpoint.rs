//! Checkpoint files: a small versioned, checksummed container, written atomically.
//!
//! Layout (little endian): magic `FLAPAICK` (8 bytes), format version (u32), kind (u32: which
//! agent family wrote it), payload length (u64), CRC-32 of the payload (u32), then the payload
//! (postcard). A file is replaced by writing a sibling `.tmp`, syncing it, and renaming it over
//! the old one, so a crash at any instant leaves either the old or the new file, never a mix.

use std::fs::{self, File};
use std::io::Write;
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

const MAGIC: &[u8; 8] = b"FLAPAICK";
/// The newest format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 4 + 8 + 4;

/// Which agent family a checkpoint belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    Tabular = 1,
    Network = 2,
}

impl Kind {
    fn name(code: u32) -> String {
        match code {
            1 => "tabular".into(),
            2 => "network".into(),
            n => format!("unknown kind {n}"),
        }
    }
}

/// Serializes `value` into a checkpoint file at `path`, atomically.
pub fn save<T: Serialize>(path: &Path, kind: Kind, value: &T) -> Result<()> {
    let payload = postcard::to_stdvec(value).map_err(|e| {
        Error::invalid(format!("{}: cannot encode checkpoint: {e}", path.display()))
    })?;
    let mut bytes = Vec::with_capacity(HEADER + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&(kind as u32).to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);
    write_atomic(path, &bytes)
}

/// Reads a checkpoint of `kind` from `path`; every problem is an error naming the file.
pub fn load<T: DeserializeOwned>(path: &Path, kind: Kind) -> Result<T> {
    let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |what: String| Error::invalid(format!("{}: {what}", path.display()));
    if bytes.len() < HEADER {
        return Err(bad(format!(
            "truncated checkpoint: {} bytes, the header alone is {HEADER}",
            bytes.len()
        )));
    }
    if &bytes[..8] != MAGIC {
        return Err(bad("not a flapai checkpoint (wrong magic bytes)".into()));
    }
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap());
    let version = u32_at(8);
    if version > FORMAT_VERSION {
        return Err(bad(format!(
            "checkpoint format {version} is newer than this flapai reads ({FORMAT_VERSION}): upgrade flapai"
        )));
    }
    let found = u32_at(12);
    if found != kind as u32 {
        return Err(bad(format!(
            "a {} checkpoint, but this run needs a {} one",
            Kind::name(found),
            Kind::name(kind as u32)
        )));
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap());
    let payload = &bytes[HEADER..];
    if payload.len() as u64 != len {
        return Err(bad(format!(
            "truncated or padded checkpoint: the header promises {len} payload bytes, the file has {}",
            payload.len()
        )));
    }
    if crc32fast::hash(payload) != u32_at(24) {
        return Err(bad("corrupt checkpoint: checksum mismatch".into()));
    }
    postcard::from_bytes(payload).map_err(|e| bad(format!("corrupt checkpoint: {e}")))
}

/// Writes `bytes` to `path` through a synced temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            // Persist the rename itself; not every platform can open a directory.
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    })();
    result.map_err(|e: std::io::Error| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_every_kind_of_damage_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ckpt");
        let value = (7u64, vec![1.5f64, -2.0], "x".to_string());
        save(&path, Kind::Tabular, &value).unwrap();
        let back: (u64, Vec<f64>, String) = load(&path, Kind::Tabular).unwrap();
        assert_eq!(back, value);

        let good = fs::read(&path).unwrap();
        let err = |bytes: &[u8]| {
            fs::write(&path, bytes).unwrap();
            load::<(u64, Vec<f64>, String)>(&path, Kind::Tabular)
                .unwrap_err()
                .to_string()
        };
        assert!(err(&[]).contains("truncated checkpoint: 0 bytes"));
        assert!(err(&good[..HEADER]).contains("the header promises"));
        assert!(err(&good[..good.len() / 2]).contains("truncated"));
        assert!(
            err(b"PK\x03\x04 this is a zip file, not ours").contains("not a flapai checkpoint")
        );
        let mut flipped = good.clone();
        *flipped.last_mut().unwrap() ^= 0xff;
        assert!(err(&flipped).contains("checksum mismatch"));
        let mut newer = good.clone();
        newer[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
        assert!(err(&newer).contains("newer than this flapai reads"));
        let mut other = good.clone();
        other[12..16].copy_from_slice(&9u32.to_le_bytes());
        assert!(err(&other).contains("unknown kind 9"));
        fs::write(&path, &good).unwrap();
        assert!(load::<(u64, Vec<f64>, String)>(&path, Kind::Tabular).is_ok());
    }
}
