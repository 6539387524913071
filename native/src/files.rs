//! File-system helpers: atomic writes (`<path>.tmp`, then rename) and early writability checks.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::errors::BadInput;

/// A file being written to `<path>.tmp`; [`AtomicFile::commit`] renames it onto `path`, so readers
/// never see a half-written file. Dropped without commit, the temporary file is removed.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<BufWriter<File>>,
}

/// `<path>.tmp`.
fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

impl AtomicFile {
    /// Creates `<path>.tmp` (failing early when the directory is not writable).
    pub fn create(path: &Path) -> anyhow::Result<AtomicFile> {
        let tmp = tmp_path(path);
        let file = File::create(&tmp).with_context(|| format!("cannot write {}", tmp.display()))?;
        Ok(AtomicFile { path: path.to_owned(), tmp, writer: Some(BufWriter::new(file)) })
    }

    /// The buffered writer (seekable, as MCAP writing needs).
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("AtomicFile writer used after commit")
    }

    /// Flushes, syncs and renames the temporary file onto the final path.
    pub fn commit(mut self) -> anyhow::Result<()> {
        let writer = self.writer.take().expect("AtomicFile committed twice");
        let file = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write {}", self.tmp.display()))?;
        file.sync_all().with_context(|| format!("cannot sync {}", self.tmp.display()))?;
        drop(file);
        fs::rename(&self.tmp, &self.path)
            .with_context(|| format!("cannot rename {} to {}", self.tmp.display(), self.path.display()))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.writer().write_all(bytes).with_context(|| format!("cannot write {}", path.display()))?;
    f.commit()
}

/// Creates `dir` (and its parents) and checks that files can be created in it, so an unwritable
/// output is reported as bad input before any work.
pub fn ensure_writable_dir(dir: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(dir)
        .map_err(|e| BadInput(format!("cannot create output directory {}: {e}", dir.display())))?;
    let probe = dir.join(".regen-write-probe");
    File::create(&probe)
        .map_err(|e| BadInput(format!("output directory {} is not writable: {e}", dir.display())))?;
    let _ = fs::remove_file(&probe);
    Ok(())
}

/// Checks that the file `path` can be created (its directory exists and is writable), without
/// leaving anything behind.
pub fn ensure_writable_file(path: &Path) -> anyhow::Result<()> {
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(BadInput(format!("output directory {} does not exist", parent.display())).into());
    }
    let tmp = tmp_path(path);
    File::create(&tmp).map_err(|e| BadInput(format!("cannot write {}: {e}", path.display())))?;
    let _ = fs::remove_file(&tmp);
    Ok(())
}
