//! The e-stop latch on disk, so that a restart cannot silently clear it.
//!
//! Two small files in the bridge's state directory (systemd's `StateDirectory`, a temp dir in
//! tests):
//! * `estop`: present while the e-stop is latched; holds the reason.
//! * `running`: a marker made at start and removed only on a clean exit. Found at start, it
//!   means the previous run ended without one (a panic, `kill -9`, the OOM killer, a power
//!   cut): nobody knows what the robot was doing, so the bridge starts latched and says why.
//!
//! Writes go to a temporary file that is synced and renamed into place, so a crash mid-write
//! leaves the old file or the new one, never half of one.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

/// The latch file.
pub const ESTOP_FILE: &str = "estop";
/// The unclean-exit marker.
pub const RUNNING_FILE: &str = "running";

/// Why a bridge that finds the running marker starts latched.
pub const UNCLEAN: &str =
    "the previous bridge run ended without a clean stop (crash, kill -9, power loss)";

/// The state directory could not be used.
#[derive(Debug, Error)]
#[error("e-stop state directory {dir}: {what}: {source}")]
pub struct LatchError {
    pub dir: PathBuf,
    pub what: &'static str,
    #[source]
    pub source: io::Error,
}

/// The latch's files.
#[derive(Debug)]
pub struct LatchStore {
    dir: PathBuf,
}

impl LatchStore {
    /// Opens `dir` (creating it), and says whether the bridge must start latched and why:
    /// the latch was on when the previous run stopped, or that run did not stop cleanly. Then
    /// marks this run as running.
    pub fn open(dir: &Path) -> Result<(LatchStore, Option<String>), LatchError> {
        let err = |what, source| LatchError { dir: dir.to_owned(), what, source };
        fs::create_dir_all(dir).map_err(|e| err("cannot create it", e))?;
        let store = LatchStore { dir: dir.to_owned() };
        let latched = match fs::read_to_string(store.path(ESTOP_FILE)) {
            Ok(reason) => Some(reason.trim().to_owned()),
            Err(e) if e.kind() == io::ErrorKind::NotFound => None,
            // Unreadable: fail safe, as if latched.
            Err(e) => Some(format!("the latch file cannot be read ({e}): latched to be safe")),
        };
        let unclean = store.path(RUNNING_FILE).exists();
        let why = match (latched, unclean) {
            (Some(l), _) => Some(format!("latched before the restart: {l}")),
            (None, true) => {
                let why = UNCLEAN.to_owned();
                // Keep it latched across another restart until someone releases it.
                store.save(Some(&why)).map_err(|e| err("cannot write the latch", e))?;
                Some(why)
            }
            (None, false) => None,
        };
        store
            .write(RUNNING_FILE, &std::process::id().to_string())
            .map_err(|e| err("cannot write the running marker", e))?;
        Ok((store, why))
    }

    /// Records the latch: `Some(reason)` latched, `None` released.
    pub fn save(&self, latched: Option<&str>) -> io::Result<()> {
        match latched {
            Some(reason) => self.write(ESTOP_FILE, reason),
            None => match fs::remove_file(self.path(ESTOP_FILE)) {
                Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
                _ => sync_dir(&self.dir),
            },
        }
    }

    /// A clean exit: the next start is latched only if the latch is on.
    pub fn clean_exit(&self) -> io::Result<()> {
        fs::remove_file(self.path(RUNNING_FILE))?;
        sync_dir(&self.dir)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn write(&self, name: &str, text: &str) -> io::Result<()> {
        let tmp = self.path(&format!(".{name}.tmp"));
        let mut f = fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        fs::rename(&tmp, self.path(name))?;
        sync_dir(&self.dir)
    }
}

/// Makes a rename or removal in `dir` durable.
fn sync_dir(dir: &Path) -> io::Result<()> {
    fs::File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("omni-latch-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_clean_stop_without_a_latch_starts_unlatched() {
        let d = dir("clean");
        let (store, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why, None);
        store.clean_exit().unwrap();
        let (store, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why, None);
        store.clean_exit().unwrap();
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_latch_survives_a_clean_restart_until_released() {
        let d = dir("latched");
        let (store, _) = LatchStore::open(&d).unwrap();
        store.save(Some("bumper")).unwrap();
        store.clean_exit().unwrap();
        let (store, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why.as_deref(), Some("latched before the restart: bumper"));
        store.save(None).unwrap();
        store.clean_exit().unwrap();
        let (_, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why, None);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_unclean_exit_starts_latched_and_stays_so_until_released() {
        let d = dir("unclean");
        let (store, _) = LatchStore::open(&d).unwrap();
        drop(store); // No clean_exit: as after a panic or kill -9.
        let (store, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why.as_deref(), Some(UNCLEAN));
        // Restarted cleanly but not released: still latched, the first reason kept.
        store.clean_exit().unwrap();
        let (store, why) = LatchStore::open(&d).unwrap();
        assert_eq!(why, Some(format!("latched before the restart: {UNCLEAN}")));
        store.save(None).unwrap();
        store.clean_exit().unwrap();
        fs::remove_dir_all(&d).unwrap();
    }
}
