//! The `replay` backend: a recorded raw input stream (JSON lines written by `input::Recorder`)
//! played back into the link at its own timing, for tests and reproducible benchmarks.

use std::io::BufRead;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::device::{DeviceError, MasterDevice};
use super::input::{InputLink, RecordLine};

/// Reads a recording. Lines that do not parse are returned as errors with their line number, so
/// a damaged file is reported rather than half played.
pub fn read_recording(path: &Path) -> Result<Vec<RecordLine>, DeviceError> {
    let file = std::fs::File::open(path)?;
    let mut lines = Vec::new();
    for (index, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let record: RecordLine = serde_json::from_str(&line)
            .map_err(|e| DeviceError::Backend(format!("{}:{}: {e}", path.display(), index + 1)))?;
        // at most a year: a bigger value is a damaged file
        if !(record.t_secs >= 0.0 && record.t_secs <= 3.2e7) {
            return Err(DeviceError::Backend(format!(
                "{}:{}: t_secs must be in [0, 3.2e7]",
                path.display(),
                index + 1
            )));
        }
        lines.push(record);
    }
    Ok(lines)
}

/// Plays a recording once, from the session's first read of the link (a session that takes a
/// while to start, like the operator window opening its renderer, misses nothing).
pub struct ReplayMaster {
    link: Arc<InputLink>,
    stop: Arc<AtomicBool>,
    finished: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for ReplayMaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplayMaster")
            .field("finished", &self.finished.load(Ordering::Relaxed))
            .finish()
    }
}

impl ReplayMaster {
    pub fn open(path: &Path, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let records = read_recording(path)?;
        link.set_detail(format!(
            "replaying {} events from {}",
            records.len(),
            path.display()
        ));
        Self::play(records, link)
    }

    /// Plays `records` (sorted by time) on a thread named `teleop-replay`, from the link's
    /// first `take_for_step`; each event is pushed with the receive time it is actually
    /// delivered at.
    pub fn play(records: Vec<RecordLine>, link: Arc<InputLink>) -> Result<Self, DeviceError> {
        let stop = Arc::new(AtomicBool::new(false));
        let finished = Arc::new(AtomicBool::new(false));
        let thread = std::thread::Builder::new()
            .name("teleop-replay".into())
            .spawn({
                let (link, stop, finished) = (link.clone(), stop.clone(), finished.clone());
                move || {
                    link.set_connected(true);
                    while !link.consumer_started() {
                        if stop.load(Ordering::Relaxed) {
                            return;
                        }
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    let start = Instant::now();
                    for record in records {
                        let offset =
                            Duration::try_from_secs_f64(record.t_secs).unwrap_or(Duration::ZERO);
                        let due = start.checked_add(offset).unwrap_or(start);
                        // sleep to within 1 ms, then spin: replay timing is what tests measure
                        loop {
                            if stop.load(Ordering::Relaxed) {
                                return;
                            }
                            let now = Instant::now();
                            if now >= due {
                                break;
                            }
                            let left = due - now;
                            if left > Duration::from_millis(1) {
                                std::thread::sleep(left - Duration::from_millis(1));
                            } else {
                                std::hint::spin_loop();
                            }
                        }
                        let _ = link.push(record.input, Instant::now());
                    }
                    finished.store(true, Ordering::Relaxed);
                    link.set_connected(false);
                }
            })?;
        Ok(Self {
            link,
            stop,
            finished,
            thread: Some(thread),
        })
    }

    /// Every event has been delivered.
    pub fn finished(&self) -> bool {
        self.finished.load(Ordering::Relaxed)
    }
}

impl MasterDevice for ReplayMaster {
    fn name(&self) -> &'static str {
        "replay"
    }

    fn link(&self) -> &Arc<InputLink> {
        &self.link
    }
}

impl Drop for ReplayMaster {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
