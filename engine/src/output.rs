//! Output files, atomically: write to a temporary file in the destination's
//! folder, then rename it over the destination, so that an existing file is
//! replaced only by a complete new one.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Outputs being written right now: `(destination, temporary file)`. On an
/// interrupt the temporaries are removed and the destinations named as not
/// finished; everything already committed is complete by construction.
static PENDING: Mutex<Vec<(PathBuf, PathBuf)>> = Mutex::new(Vec::new());

fn pending_add(dest: &Path, tmp: &Path) {
    if let Ok(mut p) = PENDING.lock() {
        p.push((dest.to_path_buf(), tmp.to_path_buf()));
    }
}

fn pending_remove(tmp: &Path) {
    if let Ok(mut p) = PENDING.lock() {
        p.retain(|(_, t)| t != tmp);
    }
}

/// For an interrupt handler: remove the temporary files of the outputs in
/// progress and return their destinations, which were not finished (every
/// other output file is complete, since each is renamed into place only
/// when done). Never blocks: a handler may run while a writer holds the
/// list, and then gets an empty one.
#[must_use]
pub fn abandon_unfinished() -> Vec<PathBuf> {
    let pending: Vec<(PathBuf, PathBuf)> =
        PENDING.try_lock().map(|p| p.clone()).unwrap_or_default();
    for (_, tmp) in &pending {
        let _ = fs::remove_file(tmp);
    }
    pending.into_iter().map(|(d, _)| d).collect()
}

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
        pending_add(dest, &tmp);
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
    pub fn commit(self) -> io::Result<()> {
        let dest = self.dest.clone();
        self.commit_as(&dest)
    }

    /// Flush, sync and rename to `dest` instead of the destination given at
    /// creation (a streamed run that failed midway lands in
    /// `OUT.incomplete.csv`, leaving `OUT.csv` untouched). `dest` must be in
    /// the same folder.
    ///
    /// # Errors
    /// Writing, syncing or renaming failed; `dest` is then unchanged and
    /// the temporary file removed.
    pub fn commit_as(mut self, dest: &Path) -> io::Result<()> {
        let out = self.out.take().expect("not yet committed");
        let finish = || -> io::Result<()> {
            let file = out.into_inner().map_err(io::IntoInnerError::into_error)?;
            file.sync_all()?;
            drop(file);
            fs::rename(&self.tmp, dest)
        };
        let r = finish();
        if r.is_err() {
            let _ = fs::remove_file(&self.tmp);
        }
        pending_remove(&self.tmp);
        r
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
            pending_remove(&self.tmp);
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
        let tmp = dir.join(format!(".{stem}.{}.tmp{ext}", std::process::id()));
        pending_add(dest, &tmp);
        AtomicPath {
            dest: dest.to_path_buf(),
            tmp,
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
    /// The rename failed (the temporary file is then removed).
    pub fn commit(mut self) -> io::Result<()> {
        self.done = true;
        let r = fs::rename(&self.tmp, &self.dest);
        if r.is_err() {
            let _ = fs::remove_file(&self.tmp);
        }
        pending_remove(&self.tmp);
        r
    }
}

impl Drop for AtomicPath {
    fn drop(&mut self) {
        if !self.done {
            let _ = fs::remove_file(&self.tmp);
            pending_remove(&self.tmp);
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

    #[test]
    fn a_failed_rename_leaves_no_temporary() {
        let dir =
            std::env::temp_dir().join(format!("kanegen-atomic-rename-{}", std::process::id()));
        fs::create_dir_all(dir.join("folder")).unwrap();
        // The destination is a folder: the text is written, the rename fails.
        assert!(write(&dir.join("folder"), b"text").is_err());
        let tmp = AtomicPath::new(&dir.join("folder"));
        fs::write(tmp.path(), b"text").unwrap();
        assert!(tmp.commit().is_err());
        let left: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, ["folder"], "no temporary left");
        fs::remove_dir_all(&dir).unwrap();
    }
}
