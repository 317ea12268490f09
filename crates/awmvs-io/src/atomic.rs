//! Atomic file writes: a crash or a full disk never leaves a half-written file under the
//! final name (a later run would otherwise read a truncated depth map as valid).

use crate::IoError;
use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `path` by calling `f` on a buffered temporary file in the same directory, then
/// renaming it over `path`. Creates missing parent directories. On any error the temporary
/// file is removed and `path` is untouched.
pub fn write_atomic(
    path: &Path,
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), IoError> {
    let file_name = path.file_name().ok_or_else(|| {
        IoError::invalid(path, "expected a file path, found a directory-like path")
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    fs::create_dir_all(&dir).map_err(|e| IoError::io(&dir, e))?;
    let (tmp, file) = create_temp(&dir, file_name)?;
    let result = write_and_sync(file, f).map_err(|e| IoError::io(path, e));
    let result = result.and_then(|()| fs::rename(&tmp, path).map_err(|e| IoError::io(path, e)));
    if result.is_err() {
        // Best effort: the temp file is garbage now, and the original error matters more.
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// A fresh hidden temp file next to the target (same directory, so the rename is atomic).
fn create_temp(dir: &Path, file_name: &std::ffi::OsStr) -> Result<(PathBuf, File), IoError> {
    let mut last_err = None;
    for _ in 0..16 {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let mut name = std::ffi::OsString::from(".");
        name.push(file_name);
        name.push(format!(".{}.{n}.tmp", std::process::id()));
        let tmp = dir.join(name);
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(file) => return Ok((tmp, file)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last_err = Some((tmp, e)),
            Err(e) => return Err(IoError::io(tmp, e)),
        }
    }
    match last_err {
        Some((tmp, e)) => Err(IoError::io(tmp, e)),
        None => Err(IoError::invalid(dir, "could not create a temporary file")),
    }
}

/// Whether `name` is one of [`write_atomic`]'s temp names, `.NAME.PID.N.tmp`.
fn is_temp_name(name: &str) -> bool {
    let Some(stem) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
        return false;
    };
    let mut fields = stem.rsplitn(3, '.');
    let numeric =
        |f: Option<&str>| f.is_some_and(|f| !f.is_empty() && f.bytes().all(|b| b.is_ascii_digit()));
    numeric(fields.next()) && numeric(fields.next()) && fields.next().is_some_and(|n| !n.is_empty())
}

/// Removes the temp files a killed [`write_atomic`] left in `dir` (not in its subfolders);
/// returns how many. A missing `dir` has none. Only for folders one process writes at a time.
pub fn remove_stale_temps(dir: &Path) -> Result<usize, IoError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(IoError::io(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| IoError::io(dir, e))?;
        let path = entry.path();
        if entry.file_name().to_str().is_some_and(is_temp_name) && path.is_file() {
            fs::remove_file(&path).map_err(|e| IoError::io(&path, e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

fn write_and_sync(
    file: File,
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut w = BufWriter::new(file);
    f(&mut w)?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    // Data must be on disk before the rename makes it visible under the final name.
    file.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_creates_parents() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a/b/c.txt");
        write_atomic(&p, |w| w.write_all(b"hello")).unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"hello");
        write_atomic(&p, |w| w.write_all(b"second")).unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"second");
        // No temp files left behind.
        assert_eq!(fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
    }

    #[test]
    fn stale_temps_are_recognised_and_removed() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            ".00000001.pfm.4242.7.tmp",
            ".a.b.txt.1.0.tmp",
            "00000001.pfm",
            ".hidden",
            ".x.12.tmp",
            ".y.z.1a.2.tmp",
        ] {
            fs::write(dir.path().join(name), b"x").unwrap();
        }
        assert_eq!(remove_stale_temps(dir.path()).unwrap(), 2);
        let mut left: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [".hidden", ".x.12.tmp", ".y.z.1a.2.tmp", "00000001.pfm"]
        );
        assert_eq!(remove_stale_temps(&dir.path().join("none")).unwrap(), 0);
    }

    #[test]
    fn failure_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.txt");
        fs::write(&p, b"old").unwrap();
        let e = write_atomic(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("c.txt"), "{e}");
        assert!(e.to_string().contains("disk full"), "{e}");
        assert_eq!(fs::read(&p).unwrap(), b"old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
