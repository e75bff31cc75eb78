//! Watching the pipeline file for edits, with the `notify` crate.
//!
//! Editors save by writing in place or by renaming a new file over the old one, so the watch is
//! on the file's directory and filtered by name. Bursts of events from one save are folded:
//! [`PipelineWatcher::changed`] reports a change once the file has been quiet for a moment.

use crossbeam_channel::Receiver;
use notify::{RecommendedWatcher, RecursiveMode, Watcher};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long the file must stay untouched after an event before it is read.
const SETTLE: Duration = Duration::from_millis(150);

pub struct PipelineWatcher {
    _watcher: RecommendedWatcher,
    events: Receiver<()>,
    pending_since: Option<Instant>,
}

impl PipelineWatcher {
    pub fn new(file: &Path) -> Result<Self, String> {
        let file = std::fs::canonicalize(file).map_err(|e| format!("{}: {e}", file.display()))?;
        let dir = file
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let name = file.file_name().map(|n| n.to_os_string());
        let (tx, events) = crossbeam_channel::bounded(64);
        let mut watcher = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
            if let Ok(ev) = res {
                // Reading the file for a reload is an access event too: only changes count.
                let change = matches!(
                    ev.kind,
                    notify::EventKind::Create(_)
                        | notify::EventKind::Modify(_)
                        | notify::EventKind::Remove(_)
                );
                if change
                    && ev
                        .paths
                        .iter()
                        .any(|p| p.file_name().map(|n| n.to_os_string()) == name)
                {
                    let _ = tx.try_send(());
                }
            }
        })
        .map_err(|e| format!("cannot watch {}: {e}", file.display()))?;
        watcher
            .watch(&dir, RecursiveMode::NonRecursive)
            .map_err(|e| format!("cannot watch {}: {e}", dir.display()))?;
        Ok(PipelineWatcher {
            _watcher: watcher,
            events,
            pending_since: None,
        })
    }

    /// True once after a save, when the file has settled.
    pub fn changed(&mut self) -> bool {
        while self.events.try_recv().is_ok() {
            self.pending_since = Some(Instant::now());
        }
        match self.pending_since {
            Some(t) if t.elapsed() >= SETTLE => {
                self.pending_since = None;
                true
            }
            _ => false,
        }
    }
}
