//! Outputs that appear whole or not at all: a file or a directory is built beside its
//! destination and renamed into place, so a failure never leaves anything half-written.

use crate::model::MODEL_FILE;
use crate::{Error, Result};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written beside its destination: a temporary sibling that
/// [`AtomicFile::commit`] renames over `path`. Dropped without a commit, it is removed and
/// `path` is left as it was. For outputs written piece by piece (movie frames) or by another
/// program (ffmpeg writes [`AtomicFile::temp_path`]); [`write_atomically`] is the one-shot form.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    temp: tempfile::NamedTempFile,
}

impl AtomicFile {
    /// Create the temporary sibling of `path`. Errors name `path`.
    pub fn create(path: &Path) -> Result<AtomicFile> {
        let dir = match path.parent() {
            Some(dir) if !dir.as_os_str().is_empty() => dir,
            _ => Path::new("."),
        };
        let mut builder = tempfile::Builder::new();
        builder.prefix(".kneesim-").suffix(".part");
        // tempfile creates owner-only files (0600); the renamed result should get the mode
        // `File::create` would give it, so ask for 0666 and let the umask narrow it.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o666));
        }
        let temp = builder.tempfile_in(dir).map_err(|e| {
            Error::file(
                path,
                format!("cannot create a temporary file beside it: {e}"),
            )
        })?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            temp,
        })
    }

    /// The destination.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the contents are written until the commit.
    pub fn temp_path(&self) -> &Path {
        self.temp.path()
    }

    /// The open temporary file.
    pub fn file(&mut self) -> &mut std::fs::File {
        self.temp.as_file_mut()
    }

    /// Flush the contents to disk and rename them over the destination.
    pub fn commit(self) -> Result<()> {
        let path = self.path;
        self.temp
            .as_file()
            .sync_all()
            .map_err(|e| Error::io(&path, e))?;
        self.temp
            .persist(&path)
            .map_err(|e| Error::io(&path, e.error))?;
        Ok(())
    }
}

/// Write a file atomically: `write` fills a temporary file in the same directory, which is
/// then renamed over `path`. On any error the temporary file is removed and `path` is left
/// as it was, so no half-written file remains. Errors name `path`.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    {
        let mut out = BufWriter::new(file.file());
        write(&mut out)
            .and_then(|()| out.flush())
            .map_err(|e| Error::io(path, e))?;
    }
    file.commit()
}

/// Build a directory's contents in a temporary sibling directory and move it into place only
/// when `fill` succeeds, so a failure leaves nothing half-written. An existing `dir` is
/// replaced if it is empty or holds a `model.toml` (an earlier kneesim output); any other
/// existing directory is refused rather than deleted.
pub fn write_directory_atomically(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    check_replaceable(dir)?;
    std::fs::create_dir_all(&parent).map_err(|e| Error::io(&parent, e))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}.tmp-"))
        .tempdir_in(&parent)
        .map_err(|e| Error::io(&parent, e))?;
    fill(tmp.path())?;
    let tmp_path = tmp.keep();
    if dir.exists() {
        let old = parent.join(format!(".{name}.old-{}", std::process::id()));
        std::fs::rename(dir, &old).map_err(|e| Error::io(dir, e))?;
        if let Err(e) = std::fs::rename(&tmp_path, dir) {
            let _ = std::fs::rename(&old, dir);
            let _ = std::fs::remove_dir_all(&tmp_path);
            return Err(Error::io(dir, e));
        }
        let _ = std::fs::remove_dir_all(&old);
    } else if let Err(e) = std::fs::rename(&tmp_path, dir) {
        let _ = std::fs::remove_dir_all(&tmp_path);
        return Err(Error::io(dir, e));
    }
    Ok(())
}

/// Whether [`write_directory_atomically`] may write `dir`: it does not exist, or it is an
/// empty directory or an earlier kneesim output. For checking before long work.
pub fn check_replaceable(dir: &Path) -> Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(Error::file(dir, "exists and is not a directory"));
        }
        let empty = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .next()
            .is_none();
        if !empty && !dir.join(MODEL_FILE).exists() && !dir.join(OUTPUT_MARKER).exists() {
            return Err(Error::file(
                dir,
                "exists and is not a kneesim output directory; refusing to replace it",
            ));
        }
    }
    Ok(())
}

/// A file kneesim writes into every output directory that is not a model directory, so
/// that re-running a command may replace it.
pub const OUTPUT_MARKER: &str = ".kneesim-output";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_leaves_nothing_behind_on_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        std::fs::write(&path, b"old").unwrap();
        let result = write_atomically(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("disk on fire"))
        });
        let err = result.unwrap_err();
        assert!(err.to_string().contains("disk on fire"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomically(&path, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn atomic_write_gives_the_mode_file_create_would() {
        let dir = tempfile::tempdir().unwrap();
        let reference = dir.path().join("reference");
        std::fs::File::create(&reference).unwrap();
        let path = dir.path().join("written");
        write_atomically(&path, |w| w.write_all(b"x")).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions();
        assert_eq!(mode(&path), mode(&reference));
    }
}
