//! Checkpoint files: a small versioned, checksummed container, written atomically.
//!
//! Layout (little endian): magic `FLAPAICK` (8 bytes), format version (u32), kind (u32: which
//! agent family wrote it), payload length (u64), CRC-32 of the payload (u32), then the payload
//! (postcard). A file is replaced by writing a sibling `.tmp`, syncing it, and renaming it over
//! the old one, so a crash at any instant leaves either the old or the new file, never a mix.

use std::fs::{self, File};
use std::io::{BufWriter, Cursor, Seek, SeekFrom, Write};
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

const MAGIC: &[u8; 8] = b"FLAPAICK";
/// The newest format this build writes and reads.
/// 2: network checkpoints store the replay memory as episodes of observations stored once.
/// 3: network checkpoints hold the games in progress of every env.
pub const FORMAT_VERSION: u32 = 3;
const HEADER: usize = 8 + 4 + 4 + 8 + 4;

/// Which agent family a checkpoint belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    /// A tabular agent's table and counters.
    Tabular = 1,
    /// A network agent's networks, optimizer, memory and counters.
    Network = 2,
    /// A network checkpoint packed without its replay memory's observations
    /// (`crate::agents::net::pack`).
    PackedNetwork = 3,
}

impl Kind {
    fn name(code: u32) -> String {
        match code {
            1 => "tabular".into(),
            2 => "network".into(),
            3 => "packed network (`flapai unpack` gives it back whole)".into(),
            n => format!("unknown kind {n}"),
        }
    }
}

/// Serializes `value` into a checkpoint file at `path`, atomically. The payload is streamed
/// to the file (a replay memory of frames is hundreds of MB: it is never copied in memory).
pub fn save<T: Serialize>(path: &Path, kind: Kind, value: &T) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let result = File::create(&tmp).and_then(|f| {
        let f = write_to(BufWriter::with_capacity(1 << 20, f), kind, value)?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()
    });
    result
        .map_err(|e| {
            let _ = fs::remove_file(&tmp);
            Error::io(path, e)
        })
        .and_then(|()| commit(&tmp, path))
}

/// The bytes of a checkpoint of `kind` holding `value`: what [`save`] writes to a file (where
/// there are no files, as in a web page).
pub fn encode<T: Serialize>(kind: Kind, value: &T) -> Result<Vec<u8>> {
    write_to(Cursor::new(Vec::new()), kind, value)
        .map(Cursor::into_inner)
        .map_err(|e| Error::invalid(format!("cannot encode the checkpoint: {e}")))
}

/// Writes the header and `value`'s payload to `f`, then the payload's length and checksum into
/// the header.
fn write_to<W: Write + Seek, T: Serialize>(mut f: W, kind: Kind, value: &T) -> std::io::Result<W> {
    f.write_all(MAGIC)?;
    f.write_all(&FORMAT_VERSION.to_le_bytes())?;
    f.write_all(&(kind as u32).to_le_bytes())?;
    f.write_all(&[0; 12])?; // length and checksum, filled in below
    let mut body = Checksummed {
        inner: f,
        crc: crc32fast::Hasher::new(),
        len: 0,
        error: None,
    };
    if let Err(e) = postcard::to_io(value, &mut body) {
        // postcard reports any write failure as a full buffer: give the real one.
        return Err(body
            .error
            .take()
            .unwrap_or_else(|| std::io::Error::other(e)));
    }
    let (len, crc) = (body.len, body.crc.finalize());
    let mut f = body.inner;
    f.flush()?;
    f.seek(SeekFrom::Start(16))?;
    f.write_all(&len.to_le_bytes())?;
    f.write_all(&crc.to_le_bytes())?;
    f.flush()?;
    Ok(f)
}

/// A writer that counts and checksums what passes through it.
struct Checksummed<W> {
    inner: W,
    crc: crc32fast::Hasher,
    len: u64,
    /// The first write error (postcard hides it behind its own).
    error: Option<std::io::Error>,
}

impl<W: Write> Write for Checksummed<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf).map_err(|e| self.keep(e))?;
        self.crc.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().map_err(|e| self.keep(e))
    }
}

impl<W> Checksummed<W> {
    /// Keeps the first error and gives back a copy of it.
    fn keep(&mut self, e: std::io::Error) -> std::io::Error {
        let copy = std::io::Error::new(e.kind(), e.to_string());
        self.error.get_or_insert(e);
        copy
    }
}

/// The format version, payload length and payload checksum in a checkpoint's header; `None`
/// where `bytes` are too short to hold one or are not a checkpoint.
pub fn header(bytes: &[u8]) -> Option<(u32, u64, u32)> {
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return None;
    }
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap());
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap());
    Some((u32_at(8), len, u32_at(24)))
}

/// Reads a checkpoint of `kind` from `path`; every problem is an error naming the file.
pub fn load<T: DeserializeOwned>(path: &Path, kind: Kind) -> Result<T> {
    load_with(path, kind, |_, payload| postcard::from_bytes(payload))
}

/// Reads a checkpoint of `kind` and decodes its payload with `decode(format version, payload)`
/// (older formats are decoded by the caller's own rules).
pub fn load_with<T>(
    path: &Path,
    kind: Kind,
    decode: impl FnOnce(u32, &[u8]) -> postcard::Result<T>,
) -> Result<T> {
    let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_with(&bytes, path, kind, decode)
}

/// Decodes the checkpoint `bytes` of `kind` with `decode(format version, payload)`, as
/// [`load_with`] does a file's; `path` names them in errors.
pub fn decode_with<T>(
    bytes: &[u8],
    path: &Path,
    kind: Kind,
    decode: impl FnOnce(u32, &[u8]) -> postcard::Result<T>,
) -> Result<T> {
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
    decode(version, payload).map_err(|e| bad(format!("corrupt checkpoint: {e}")))
}

/// Whether the folder `path` (which must exist) holds nothing.
pub fn is_empty_dir(path: &Path) -> Result<bool> {
    Ok(fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .next()
        .is_none())
}

/// Writes `bytes` to `path` through a synced temporary file and a rename. The temporary file's
/// name is this process's own (`NAME.PID.tmp`): an experiment's report may be written by two of
/// its tasks at once, each whole.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut name = path.file_name().unwrap_or_default().to_owned();
    name.push(format!(".{}.tmp", std::process::id()));
    let tmp = path.with_file_name(name);
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    result
        .map_err(|e: std::io::Error| {
            let _ = fs::remove_file(&tmp);
            Error::io(path, e)
        })
        .and_then(|()| commit(&tmp, path))
}

/// Renames the synced `tmp` over `path` and persists the rename.
fn commit(tmp: &Path, path: &Path) -> Result<()> {
    fs::rename(tmp, path).map_err(|e| {
        let _ = fs::remove_file(tmp);
        Error::io(path, e)
    })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // Persist the rename itself; not every platform can open a directory.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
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
