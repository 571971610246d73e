//! Atomic file output: write to a temporary file in the destination's
//! folder, then rename it over the destination, so that an existing file is
//! replaced only by a complete new one.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written; [`AtomicFile::commit`] moves it into place.
/// Dropped without `commit`, the temporary file is removed and the
/// destination is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    dest: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Start writing `dest` (through a temporary sibling file).
    ///
    /// # Errors
    /// The temporary file cannot be created (missing folder, permissions).
    pub fn create(dest: &Path) -> io::Result<AtomicFile> {
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = dest
            .file_name()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
        let file = File::create(&tmp)?;
        Ok(AtomicFile {
            dest: dest.to_path_buf(),
            tmp,
            out: Some(BufWriter::new(file)),
        })
    }

    /// Flush, sync and rename over the destination.
    ///
    /// # Errors
    /// Writing, syncing or renaming failed; the destination is then unchanged.
    pub fn commit(mut self) -> io::Result<()> {
        let out = self.out.take().expect("not yet committed");
        let file = out.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&self.tmp, &self.dest)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.out.as_mut().expect("open").write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.as_mut().expect("open").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Write `bytes` to `dest` atomically.
///
/// # Errors
/// As [`AtomicFile::create`] and [`AtomicFile::commit`].
pub fn write(dest: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(dest)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A temporary path next to `dest` for writers that need a path (image
/// encoders), and the rename that completes it.
#[derive(Debug)]
pub struct AtomicPath {
    dest: PathBuf,
    tmp: PathBuf,
    done: bool,
}

impl AtomicPath {
    /// A temporary path in `dest`'s folder, with `dest`'s extension (encoders
    /// choose the format by it).
    #[must_use]
    pub fn new(dest: &Path) -> AtomicPath {
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let stem = dest
            .file_stem()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        let ext = dest
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        AtomicPath {
            dest: dest.to_path_buf(),
            tmp: dir.join(format!(".{stem}.{}.tmp{ext}", std::process::id())),
            done: false,
        }
    }

    /// The temporary path to write.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Rename the written temporary file over the destination.
    ///
    /// # Errors
    /// The rename failed.
    pub fn commit(mut self) -> io::Result<()> {
        self.done = true;
        fs::rename(&self.tmp, &self.dest)
    }
}

impl Drop for AtomicPath {
    fn drop(&mut self) {
        if !self.done {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaced_only_on_commit() {
        let dir = std::env::temp_dir().join(format!("kanegen-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let dest = dir.join("a.txt");
        fs::write(&dest, "old").unwrap();
        {
            let mut f = AtomicFile::create(&dest).unwrap();
            f.write_all(b"new, incomplete").unwrap();
            // dropped without commit
        }
        assert_eq!(fs::read_to_string(&dest).unwrap(), "old");
        write(&dest, b"new").unwrap();
        assert_eq!(fs::read_to_string(&dest).unwrap(), "new");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1, "no temporary left");
        fs::remove_dir_all(&dir).unwrap();
    }
}
