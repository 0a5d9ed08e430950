//! `orchard-nav experiment`: closed-loop drives, one per scenario, seed and method, scored against
//! the truth — the paper's §3 (Table 1, Figs. 13–16) on the simulated orchard.
//!
//! Each method drives its own vehicle: the tracker follows that method's estimate
//! ([`closed_loop`](super::closed_loop)). Per run the folder `RUN/` (scenario, seed, method) holds
//!
//! | file | content |
//! |---|---|
//! | `estimate.tum`, `truth.tum` | the estimate and the true chassis pose at every control tick, navigation frame, UTC seconds (evo reads them) |
//! | `timeline.jsonl` | one line per tick: time, mode, pose source, fix quality, health, 95 % radius, the position's covariance (xx, xy, yy), error, lateral deviation |
//! | `events.jsonl` | the localizer's events (switches, rejected fixes, resets, RTK lost and back) |
//!
//! and the whole: `report.md` and `report.json` (the tables below), and SVG figures. Everything
//! written depends on the scenarios, seeds and methods alone (no wall-clock figure), so the same
//! experiment gives the same bytes.
//!
//! **What is measured.** Position error: horizontal distance between the estimate the tracker got
//! and the true chassis, at every tick. *Under the net*: the ticks with the true chassis under a net
//! (Table 1). *RTK out*: the ticks whose latest fix is not RTK fixed. *Coverage*: the share of ticks
//! whose true error lies inside the estimate's 95 % ellipse. *Lateral deviation*: the true chassis'
//! distance from the planned route (the paper's Figs. 13–14, max/mean/std of its magnitude).
//! *Bumpless*: the largest amount by which the estimate moved more than the truth between two ticks.
//! *Wrong fixes*: for each stretch of "fixed" reports a metre off, how far the error grew from its
//! start to 5 s after its end.
//!
//! This file runs the drives (on threads) and writes each run's folder; what is measured
//! ([`RunMetrics`]) and what is written — the runs' files, the report, the figures — are pure, in
//! `metrics.rs` and `report.rs` beside it.

mod metrics;
mod report;

pub use metrics::{Coverage, RunMetrics, paper};
pub use report::{figures, report_md, run_files};

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::closed_loop::{LoopProgress, LoopRun, LoopSettings, loop_config, run_closed_loop};
use super::run::SimError;
use super::scenario::Scenario;
use crate::config::Config;
use crate::fusion::Method;
use crate::record::atomic::{OutputError, write_atomic};

/// One run to make.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario's label in reports (its file's stem).
    pub label: String,
    pub scenario: Scenario,
    pub method: Method,
    /// What the navigator is told (`--config`, the scenario's `[navigator]`, or the defaults).
    pub navigator: Config,
    /// Where to record what the core took, if anywhere.
    pub record: Option<PathBuf>,
}

impl RunSpec {
    /// The run's folder name.
    pub fn dir_name(&self) -> String {
        format!("{}-seed{}-{}", self.label, self.scenario.seed, self.method.name())
    }
}

/// Progress of one of the runs.
#[derive(Debug, Clone)]
pub struct RunProgress {
    pub index: usize,
    pub of: usize,
    pub name: String,
    pub progress: LoopProgress,
}

/// Runs every spec on `jobs` threads; results in the specs' order.
pub fn run_all(
    specs: &[RunSpec],
    settings: &LoopSettings,
    jobs: usize,
    progress: &(dyn Fn(&RunProgress) + Sync),
) -> Result<Vec<LoopRun>, SimError> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<LoopRun, SimError>>>> = Mutex::new((0..specs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, specs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let settings = LoopSettings { record: spec.record.clone(), ..settings.clone() };
                    let name = spec.dir_name();
                    let config = loop_config(&spec.navigator, &spec.scenario, spec.method);
                    let result = run_closed_loop(&spec.scenario, &config, &settings, &mut |p| {
                        progress(&RunProgress { index: i, of: specs.len(), name: name.clone(), progress: *p });
                    });
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(result);
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();
    results.into_iter().map(|r| r.unwrap_or(Err(SimError::Config("a run did not finish".into())))).collect()
}

/// Writes a run's files ([`run_files`]) into `dir`, creating it.
pub fn write_run(dir: &Path, run: &LoopRun, start_unix_s: f64) -> Result<Vec<PathBuf>, OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io { path: dir.to_owned(), source })?;
    let mut written = Vec::new();
    for (name, text) in run_files(run, start_unix_s) {
        let path = dir.join(name);
        write_atomic(&path, text.as_bytes())?;
        written.push(path);
    }
    Ok(written)
}
