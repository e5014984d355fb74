//! Small helpers shared by commands.

use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` through a temporary file in the same folder and a rename, so
/// a reader (or a killed process) never leaves half a file behind.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = temp_path(path);
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    written.map_err(|e| {
        // A failed write leaves nothing behind: neither half a file nor the temporary.
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("cannot write {}: {e}", path.display())
    })
}

/// The temporary a write to `path` goes through: `NAME.tmp` beside it.
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// 64-bit FNV-1a hash of `bytes`: a stable identity for configs and runs (not for security).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Size limits of what the commands read, bytes. Each is far above any real file of its
/// kind and far below what would exhaust memory on a 2-core, 24 GiB machine.
pub mod limits {
    /// A scene config (TOML); the embedded paper config is about 6 kB.
    pub const CONFIG_BYTES: u64 = 4 << 20;
    /// A measurements or DOE CSV (a million rows of a few columns is ~40 MB).
    pub const CSV_BYTES: u64 = 64 << 20;
    /// A saved model or calibration JSON.
    pub const JSON_BYTES: u64 = 16 << 20;
    /// A picture file (a 40-megapixel PNG of a pile compresses far below this).
    pub const IMAGE_BYTES: u64 = 256 << 20;
    /// A run store (`runs.jsonl`): one line per run, a few kB each.
    pub const STORE_BYTES: u64 = 256 << 20;
    /// A particle dump read by `measure-pile`: 1 GiB (a text snapshot of ~10 million
    /// spheres).
    pub const DUMP_BYTES: u64 = 1 << 30;
    /// An STL mesh: 128 MiB (a binary STL of 2.7 million triangles, above
    /// `scene::stl::MAX_TRIANGLES`; an ASCII one of about 500,000).
    pub const MESH_BYTES: u64 = 128 << 20;
}

/// Why a file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// No such file (or unreadable metadata).
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The OS message.
        message: String,
    },
    /// A folder, FIFO, socket or device: reading it could block forever or never end.
    #[error("{path} is {kind}, not a regular file")]
    NotRegular {
        /// The path.
        path: String,
        /// What it is.
        kind: &'static str,
    },
    /// Larger than the limit for its kind.
    #[error("{path} is {size} bytes; a {what} may be at most {limit} bytes")]
    TooLarge {
        /// The path.
        path: String,
        /// Its size, bytes (at least; it may still be growing).
        size: u64,
        /// The limit, bytes.
        limit: u64,
        /// What it was read as.
        what: &'static str,
    },
    /// Not UTF-8 text.
    #[error("{path} is not UTF-8 text: {message}")]
    NotText {
        /// The path.
        path: String,
        /// Where the first bad byte is.
        message: String,
    },
}

impl ReadError {
    /// The reason without the path (for messages that name the path themselves).
    pub fn reason(&self) -> String {
        match self {
            ReadError::Io { message, .. } => message.clone(),
            ReadError::NotRegular { kind, .. } => format!("it is {kind}, not a regular file"),
            ReadError::TooLarge {
                size, limit, what, ..
            } => format!("it is {size} bytes; a {what} may be at most {limit} bytes"),
            ReadError::NotText { message, .. } => format!("not UTF-8 text: {message}"),
        }
    }
}

fn file_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_dir() {
        "a folder"
    } else if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_socket() {
        "a socket"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else {
        "not a regular file"
    }
}

/// Read a regular file of at most `limit` bytes. Anything else (a folder, a FIFO, a
/// device such as `/dev/zero`) is refused before a byte is read, and a file that grows
/// past the limit while it is read is refused when it does.
pub fn read_bounded(path: &Path, limit: u64, what: &'static str) -> Result<Vec<u8>, ReadError> {
    use std::io::Read;
    let p = path.display().to_string();
    let io = |e: std::io::Error| ReadError::Io {
        path: p.clone(),
        message: e.to_string(),
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(ReadError::NotRegular {
            path: p,
            kind: file_kind(&meta.file_type()),
        });
    }
    let too_large = |size| ReadError::TooLarge {
        path: p.clone(),
        size,
        limit,
        what,
    };
    if meta.len() > limit {
        return Err(too_large(meta.len()));
    }
    let f = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    f.take(limit + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_text_bounded(path: &Path, limit: u64, what: &'static str) -> Result<String, ReadError> {
    String::from_utf8(read_bounded(path, limit, what)?).map_err(|e| ReadError::NotText {
        path: path.display().to_string(),
        message: e.utf8_error().to_string(),
    })
}

/// Make sure `dir` is a folder this process can write into, creating it (and its parents)
/// if needed, before any work whose results would go there. The check writes and removes
/// a probe file, so a read-only mount or a folder without write permission is found here
/// and not after a simulation. Returns the reason otherwise (for an exit-2 refusal).
pub fn ensure_writable_dir(dir: &Path, flag: &str) -> Result<(), String> {
    if let Ok(meta) = std::fs::metadata(dir) {
        if !meta.is_dir() {
            return Err(format!(
                "{flag} {}: is {}, not a folder",
                dir.display(),
                if meta.is_file() {
                    "a file"
                } else {
                    file_kind(&meta.file_type())
                }
            ));
        }
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("{flag} {}: cannot create the folder: {e}", dir.display()))?;
    let probe = dir.join(format!(".gpudem-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"probe").map_err(|e| {
        format!(
            "{flag} {}: cannot write into the folder: {e}",
            dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Make sure a file can be written at `path`: not a folder, its folder writable.
pub fn ensure_writable_file(path: &Path, flag: &str) -> Result<(), String> {
    if path.is_dir() {
        return Err(format!(
            "{flag} {}: is a folder; give a file name",
            path.display()
        ));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    ensure_writable_dir(parent, flag)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("gpudem-util-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_file_one_byte_over_its_limit_is_refused_and_one_at_it_is_read() {
        let d = dir("limit");
        let p = d.join("f.txt");
        std::fs::write(&p, "x".repeat(100)).unwrap();
        assert_eq!(read_bounded(&p, 100, "test file").unwrap().len(), 100);
        let e = read_bounded(&p, 99, "test file").unwrap_err().to_string();
        assert!(
            e.ends_with("is 100 bytes; a test file may be at most 99 bytes"),
            "{e}"
        );
        std::fs::write(&p, [0xFFu8, 0xFE]).unwrap();
        assert!(matches!(
            read_text_bounded(&p, 100, "test file"),
            Err(ReadError::NotText { .. })
        ));
    }

    #[test]
    fn a_failed_atomic_write_leaves_nothing_behind() {
        let d = dir("atomic");
        // The rename onto a folder fails after the temporary was written.
        let target = d.join("model.json");
        std::fs::create_dir_all(&target).unwrap();
        assert!(write_atomically(&target, b"{}").is_err());
        assert!(!temp_path(&target).exists());
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        // A good write replaces the file whole.
        let ok = d.join("ok.json");
        write_atomically(&ok, b"one").unwrap();
        write_atomically(&ok, b"two").unwrap();
        assert_eq!(std::fs::read(&ok).unwrap(), b"two");
        assert!(!temp_path(&ok).exists());
    }

    #[test]
    fn an_output_folder_under_a_file_is_refused_and_a_new_one_is_made() {
        let d = dir("out");
        let f = d.join("afile");
        std::fs::write(&f, "x").unwrap();
        let e = ensure_writable_dir(&f, "--out").unwrap_err();
        assert!(e.ends_with("is a file, not a folder"), "{e}");
        assert!(ensure_writable_dir(&f.join("sub"), "--out").is_err());
        let new = d.join("a/b");
        ensure_writable_dir(&new, "--out").unwrap();
        assert!(new.is_dir());
        assert_eq!(
            std::fs::read_dir(&new).unwrap().count(),
            0,
            "the probe is removed"
        );
    }
}
