//! The atomic folder swap: how a save replaces a checkpoint folder so that every moment of it
//! leaves one complete, consistent checkpoint to read.
//!
//! The three files only make sense together (the sidecar's checksums name the tensor files'
//! bytes), so a save never rewrites them one by one in place: a crash between two renames
//! would leave a sidecar whose checksum disagrees with its model, and neither the old nor the
//! new checkpoint would load. Instead a save writes the new checkpoint into a fresh sibling
//! folder `<name>.tmp-<pid>` ([`Slot::open_staging`]), flushes every file and the folder to
//! disk, then sets the previous folder aside as `<name>.old-<pid>`, renames the new one to
//! `<name>`, flushes the parent, and only then deletes the previous one
//! ([`Slot::replace_with`]):
//! - before the first rename, `<name>` is the previous checkpoint, untouched;
//! - between the two renames `<name>` is missing, and readers read the previous checkpoint
//!   where it was set aside ([`resolve`]; the next save puts it back first,
//!   [`Slot::recover`]);
//! - after the second, `<name>` is the new checkpoint; leftovers are deleted by the next save.
//!
//! Swapping folders rather than letting the sidecar name tensor files of new names keeps the
//! layout exactly what it was: the same three fixed names, so every existing checkpoint loads,
//! older builds load new ones, `safetensors.torch.load_file("model.safetensors")` keeps
//! working, and the tensor files keep their bytes (studies compare them byte for byte); nor
//! are there orphaned tensor files to collect. Because the folder is replaced whole, a save
//! refuses a target folder that holds anything but a checkpoint's files
//! ([`CheckpointError::NotACheckpoint`]) instead of deleting it.

use std::borrow::Cow;
use std::ffi::OsString;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::error::{io_err, CheckpointError};
use super::hooks::{SaveStage, Stops};
use super::layout::{CHECKPOINT_ENTRIES, META_FILE};

/// Writes `bytes` to the new file `path` and flushes it to disk, so that a rename publishing
/// it can never publish a file whose data was still only in memory when the power went.
pub(super) fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut file = fs::File::create(path).map_err(io_err(path))?;
    file.write_all(bytes).map_err(io_err(path))?;
    file.sync_all().map_err(io_err(path))
}

/// The folder `path` is in (`.` for a bare name).
fn parent_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Flushes the entries of `dir` (names created or renamed in it) to disk. Only Unix can
/// open a folder for that; elsewhere the renames are left to the file system.
pub(super) fn sync_dir(dir: &Path) -> Result<(), CheckpointError> {
    #[cfg(unix)]
    fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(io_err(dir))?;
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file and a rename, so readers never see a
/// half-written file. For a file that stands alone
/// ([`record_task_interface`](super::record_task_interface) rewriting only the sidecar); a
/// whole checkpoint is replaced by the folder swap.
pub(super) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("tmp");
    write_synced(&tmp, bytes)?;
    fs::rename(&tmp, path).map_err(io_err(path))?;
    sync_dir(parent_of(path))
}

/// A checkpoint folder and the sibling folders a save of it uses: `<name>.tmp-<pid>` to
/// write the new checkpoint into, `<name>.old-<pid>` to set the previous one aside.
pub(super) struct Slot {
    /// The checkpoint folder.
    dir: PathBuf,
    /// The folder it is in.
    parent: PathBuf,
    /// Its name.
    name: OsString,
}

impl Slot {
    /// The slot of `dir`; a symbolic link is followed, so the folder it points to is replaced,
    /// not the link.
    pub(super) fn of(dir: &Path) -> Result<Self, CheckpointError> {
        let dir = match fs::symlink_metadata(dir) {
            Ok(m) if m.file_type().is_symlink() => fs::canonicalize(dir).map_err(io_err(dir))?,
            _ => dir.to_path_buf(),
        };
        let name = dir.file_name().map(OsString::from).ok_or_else(|| {
            let message = "a checkpoint folder needs a name of its own";
            io_err(&dir)(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                message,
            ))
        })?;
        let parent = parent_of(&dir).to_path_buf();
        Ok(Self { dir, parent, name })
    }

    /// The sibling `<name>.<kind>-<pid>` of this process.
    fn sibling(&self, kind: &str) -> PathBuf {
        let mut name = self.name.clone();
        name.push(format!(".{kind}-{}", std::process::id()));
        self.parent.join(name)
    }

    /// Every sibling `<name>.<kind>-<pid>`, of any process, sorted.
    fn siblings(&self, kind: &str) -> Vec<PathBuf> {
        let prefix = format!("{}.{kind}-", self.name.to_string_lossy());
        let Ok(entries) = fs::read_dir(&self.parent) else {
            return Vec::new();
        };
        let mut found: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .filter(|e| {
                let name = e.file_name();
                let name = name.to_string_lossy();
                name.strip_prefix(&prefix)
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            })
            .map(|e| e.path())
            .collect();
        found.sort();
        found
    }

    /// The previous checkpoint an interrupted save set aside (the most recent when, against
    /// expectation, there are several), if the checkpoint's own name is missing.
    fn set_aside(&self) -> Option<PathBuf> {
        if fs::symlink_metadata(&self.dir).is_ok() {
            return None;
        }
        let modified = |p: &PathBuf| fs::metadata(p.join(META_FILE)).and_then(|m| m.modified());
        self.siblings("old")
            .into_iter()
            .filter_map(|p| modified(&p).ok().map(|t| (t, p)))
            .max()
            .map(|(_, p)| p)
    }

    /// Undoes what an interrupted save left: puts a previous checkpoint set aside back under
    /// its name, and deletes staging folders and checkpoints already replaced (a leftover that
    /// cannot be deleted is only logged: it holds nothing the checkpoint needs).
    pub(super) fn recover(&self) -> Result<(), CheckpointError> {
        if let Some(old) = self.set_aside() {
            tracing::warn!(
                "{} is missing (a save was interrupted); restoring the previous checkpoint \
                 from {}",
                self.dir.display(),
                old.display()
            );
            fs::rename(&old, &self.dir).map_err(io_err(&self.dir))?;
            sync_dir(&self.parent)?;
        }
        for leftover in self.siblings("tmp").into_iter().chain(self.siblings("old")) {
            remove_leftover(&leftover);
        }
        Ok(())
    }

    /// Puts right what an interrupted save left, checks that the folder may be replaced and
    /// creates the empty staging folder `<name>.tmp-<pid>` to write the new checkpoint into.
    ///
    /// # Errors
    /// [`CheckpointError::NotACheckpoint`] (nothing is written then), file system errors.
    pub(super) fn open_staging(&self) -> Result<PathBuf, CheckpointError> {
        self.recover()?;
        self.check_replaceable()?;
        fs::create_dir_all(&self.parent).map_err(io_err(&self.parent))?;
        let staging = self.sibling("tmp");
        fs::create_dir(&staging).map_err(io_err(&staging))?;
        Ok(staging)
    }

    /// Deletes the staging folder of a save that failed (disk full, ...), so none is left
    /// half-written beside the checkpoint.
    pub(super) fn discard_staging(&self) {
        remove_leftover(&self.sibling("tmp"));
    }

    /// Whether the folder is absent or a checkpoint, so replacing it loses nothing else.
    fn check_replaceable(&self) -> Result<(), CheckpointError> {
        let not_ours = |entry: String| CheckpointError::NotACheckpoint {
            path: self.dir.clone(),
            entry,
        };
        match fs::metadata(&self.dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(io_err(&self.dir)(e)),
            Ok(m) if !m.is_dir() => return Err(not_ours("the path itself (a file)".into())),
            Ok(_) => {}
        }
        for entry in fs::read_dir(&self.dir).map_err(io_err(&self.dir))? {
            let name = entry.map_err(io_err(&self.dir))?.file_name();
            if !CHECKPOINT_ENTRIES.iter().any(|&ours| name == ours) {
                return Err(not_ours(name.to_string_lossy().into_owned()));
            }
        }
        Ok(())
    }

    /// Swaps the complete, flushed checkpoint in `staging` in for the folder (see the module
    /// doc for why every moment of it leaves a consistent checkpoint), stopping where `stops` says.
    /// Once the new checkpoint has its name the save has succeeded; the previous one is then
    /// deleted on a best-effort basis (the next save retries).
    pub(super) fn replace_with(
        &self,
        staging: &Path,
        stops: &mut Stops<'_>,
    ) -> Result<(), CheckpointError> {
        let aside = self.sibling("old");
        let had_previous = fs::symlink_metadata(&self.dir).is_ok();
        if had_previous {
            fs::rename(&self.dir, &aside).map_err(io_err(&self.dir))?;
        }
        if stops.after(SaveStage::OldSetAside) {
            return Ok(());
        }
        if let Err(e) = fs::rename(staging, &self.dir) {
            // Put the previous checkpoint back rather than leave the name missing.
            if had_previous {
                let _ = fs::rename(&aside, &self.dir);
            }
            return Err(io_err(&self.dir)(e));
        }
        sync_dir(&self.parent)?;
        if !stops.after(SaveStage::NewInPlace) && had_previous {
            remove_leftover(&aside);
        }
        Ok(())
    }
}

/// Deletes what a save left beside a checkpoint; a failure is logged, not returned.
fn remove_leftover(path: &Path) {
    match fs::remove_dir_all(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            tracing::warn!("could not delete {}: {e}", path.display());
        }
        _ => {}
    }
}

/// The folder to read for the checkpoint `dir`: `dir`, or, when it is missing because a save
/// was interrupted after setting the previous checkpoint aside, that previous checkpoint.
pub(super) fn resolve(dir: &Path) -> Cow<'_, Path> {
    match Slot::of(dir).ok().and_then(|slot| slot.set_aside()) {
        Some(old) => {
            tracing::warn!(
                "{} is missing (a save was interrupted); reading the previous checkpoint from {}",
                dir.display(),
                old.display()
            );
            Cow::Owned(old)
        }
        None => Cow::Borrowed(dir),
    }
}
