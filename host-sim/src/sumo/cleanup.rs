//! Nothing of a SUMO run outlives it: the `sumo` child is killed and reaped, and the temporary
//! directory of its generated trips removed, on every way out — a normal end, an error (a failed
//! start included), a panic that unwinds, and, once [`clean_up_on_signals`] is installed (the
//! `civs` command does), SIGINT, SIGTERM and SIGHUP.
//!
//! Each launch registers what it leaves behind in a process-wide list ([`Leftovers`]) before it
//! exists: the directory's path before the directory is created, the child under the list's lock
//! while it is started, so that a signal can never fall between a start and its registration.
//! Dropping the [`Leftovers`] cleans up and deregisters; the signal handler cleans up everything
//! still registered, then ends the process by the same signal (exit status 128 + signal number
//! in a shell).

use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// The `sumo` child, shared by the TraCI side, its reader thread and the signal handler.
#[derive(Clone, Debug)]
pub(crate) struct SumoChild(Arc<Mutex<Child>>);

/// A lock that outlives a panic of another holder (the child is still there to kill).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl SumoChild {
    /// Its process id.
    pub fn id(&self) -> u32 {
        lock(&self.0).id()
    }

    /// Its exit status once it has exited (reaping it), `None` while it runs.
    pub fn try_wait(&self) -> Option<ExitStatus> {
        lock(&self.0).try_wait().ok().flatten()
    }

    /// Wait for it to exit (polling, so that the signal handler can still take the lock), and
    /// reap it; `None` if its status cannot be had.
    pub fn wait_polling(&self) -> Option<ExitStatus> {
        loop {
            match lock(&self.0).try_wait() {
                Ok(Some(status)) => return Some(status),
                Ok(None) => {}
                Err(_) => return None,
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// Kill it unless it has exited, and reap it.
    pub fn kill_and_reap(&self) {
        let mut child = lock(&self.0);
        if !matches!(child.try_wait(), Ok(Some(_))) {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
}

/// One launch's registered leftovers.
struct Entry {
    key: u64,
    child: Option<SumoChild>,
    dir: Option<PathBuf>,
}

impl Entry {
    fn clean(&self) {
        if let Some(child) = &self.child {
            child.kill_and_reap();
        }
        if let Some(dir) = &self.dir {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// Every launch's leftovers not yet cleaned up. Lock order: this list, then a child.
static LIVE: Mutex<Vec<Entry>> = Mutex::new(Vec::new());

/// What one launch leaves behind: the child (killed and reaped) and the temporary directory
/// (removed) when this is dropped.
#[derive(Debug)]
pub(crate) struct Leftovers {
    key: u64,
}

impl Leftovers {
    /// Register a launch (with nothing to clean up yet).
    pub fn new() -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let key = NEXT.fetch_add(1, Ordering::Relaxed);
        lock(&LIVE).push(Entry {
            key,
            child: None,
            dir: None,
        });
        Leftovers { key }
    }

    fn with_entry<R>(&self, f: impl FnOnce(&mut Entry) -> R) -> Option<R> {
        lock(&LIVE).iter_mut().find(|e| e.key == self.key).map(f)
    }

    /// Create the directory `dir` (and its parents), removed with everything in it on drop; it
    /// is registered before it is created.
    pub fn create_temp_dir(&self, dir: &Path) -> std::io::Result<()> {
        self.with_entry(|e| e.dir = Some(dir.to_path_buf()));
        std::fs::create_dir_all(dir)
    }

    /// Start the child with `start`, holding the list's lock so that no signal is handled
    /// between its start and its registration.
    pub fn spawn<E>(&self, start: impl FnOnce() -> Result<Child, E>) -> Result<SumoChild, E> {
        let mut live = lock(&LIVE);
        let child = SumoChild(Arc::new(Mutex::new(start()?)));
        if let Some(e) = live.iter_mut().find(|e| e.key == self.key) {
            e.child = Some(child.clone());
        }
        Ok(child)
    }
}

impl Drop for Leftovers {
    /// Clean up under the list's lock, so that a signal meanwhile waits for it to finish.
    fn drop(&mut self) {
        let mut live = lock(&LIVE);
        if let Some(i) = live.iter().position(|e| e.key == self.key) {
            live.swap_remove(i).clean();
        }
    }
}

/// Handle SIGINT, SIGTERM and SIGHUP in a thread: kill and reap every SUMO child, remove every
/// temporary directory still registered, then end the process by the signal's default action.
/// Installed once; later calls do nothing.
pub fn clean_up_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    static INSTALLED: Mutex<bool> = Mutex::new(false);
    let mut installed = lock(&INSTALLED);
    if *installed {
        return Ok(());
    }
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])?;
    std::thread::Builder::new()
        .name("civs-signals".into())
        .spawn(move || {
            if let Some(signal) = signals.forever().next() {
                // Held to the end: no launch starts another child meanwhile.
                let live = lock(&LIVE);
                for e in live.iter() {
                    e.clean();
                }
                let _ = signal_hook::low_level::emulate_default_handler(signal);
                std::process::exit(128 + signal);
            }
        })?;
    *installed = true;
    Ok(())
}
