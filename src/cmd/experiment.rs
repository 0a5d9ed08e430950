//! `orchard-nav experiment`: closed-loop drives per scenario, seed and method, and their report.

use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use orchard_nav::record::atomic::write_atomic;
use orchard_nav::sim::calibration::Calibration;
use orchard_nav::sim::closed_loop::LoopSettings;
use orchard_nav::sim::experiment::{RunMetrics, RunSpec, figures, report_md, run_all, write_run};

use super::common::{Command, PAPER_SCENARIO, Paths, folder, load_config, outln};
use super::parse::simulated_seconds;
use crate::exit::{Exit, Failure, Status};

/// Drive the simulated orchard in closed loop on each localization method's own estimate and
/// score it against the truth: the paper's Table 1 (position error under the net), its path
/// tracking figures, and ours beside them.
///
/// One run per scenario, seed and method, on --jobs threads. Writes into --out a folder per
/// run (estimate.tum, truth.tum, timeline.jsonl, events.jsonl) and report.md, report.json and
/// SVG figures for the whole. The same arguments give the same bytes. Without --scenario it runs
/// the paper's orchard (built in), seed 1, every method: about ten minutes on two cores.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Scenario file (TOML), repeatable; default: the paper's orchard.
    #[arg(long)]
    pub scenario: Vec<PathBuf>,
    /// Seeds, repeatable or comma-separated; default: each scenario's own.
    #[arg(long, value_delimiter = ',')]
    pub seed: Vec<u64>,
    /// Methods to run, comma-separated: fused, paper, gnss_ins_akf.
    #[arg(long, value_delimiter = ',', default_value = "fused,paper,gnss_ins_akf", value_parser = method)]
    pub methods: Vec<orchard_nav::fusion::Method>,
    /// Simulated time of each run (s, [0, 86400]); 0 (the default) drives the whole route.
    #[arg(long, default_value_t = 0.0, value_parser = simulated_seconds)]
    pub duration: f64,
    /// Time from a scan's last point to its odometer pose (ms, 0..=2000).
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(0..=2000))]
    pub odometer_latency_ms: u64,
    /// Runs at once (1..=64); default: the machine's cores.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: Option<u64>,
    /// Install errors put into the simulated vehicle (the navigator keeps its configuration),
    /// comma-separated, each a set of runs of its own: none, install (LiDAR yaw 1°, pitch and roll
    /// 0.5°, lever arms 3 cm, track gauge 5 %, the receiver's clock 20 ms late), drawN (errors of
    /// those sizes, signs and directions drawn from seed N).
    #[arg(long, value_delimiter = ',', default_value = "none", value_parser = calibration)]
    pub calibration_error: Vec<orchard_nav::sim::calibration::Calibration>,
    /// Record what each run's navigation core took into RUN/recording/, as `run --record` does
    /// (`replay RUN/recording --config RUN/recording/config.toml --route RUN/recording/route.geojson`
    /// makes the same decisions).
    #[arg(long)]
    pub record: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

fn calibration(s: &str) -> Result<orchard_nav::sim::calibration::Calibration, String> {
    s.parse()
}

fn method(s: &str) -> Result<orchard_nav::fusion::Method, String> {
    s.parse()
}

fn scenarios(args: &ExperimentArgs) -> Result<Vec<(String, orchard_nav::sim::scenario::Scenario)>, Failure> {
    if args.scenario.is_empty() {
        let s = orchard_nav::sim::scenario::Scenario::from_toml(PAPER_SCENARIO, Path::new("paper.toml (built in)"))
            .status(Exit::Usage)?;
        return Ok(vec![("paper".into(), s)]);
    }
    let mut out = Vec::new();
    for path in &args.scenario {
        let s = orchard_nav::sim::scenario::Scenario::load(path).status(Exit::Usage)?;
        let label = path.file_stem().map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned());
        out.push((label, s));
    }
    Ok(out)
}

/// `overlay`: the `--config` file's keys, laid over every scenario's `[navigator]` table.
/// The report of the whole, for a reader and for a program.
const REPORT_MD: &str = "report.md";
const REPORT_JSON: &str = "report.json";

impl Command for ExperimentArgs {
    fn paths(&self) -> Paths {
        Paths {
            files: self.scenario.clone(),
            outputs: folder(&self.out, &[REPORT_MD, REPORT_JSON]),
            ..Paths::default()
        }
    }

    /// `--config` is checked as a configuration of its own, then its keys are laid over each
    /// scenario's navigator.
    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        let overlay = match config {
            Some(p) => {
                load_config(Some(p))?;
                let text = std::fs::read_to_string(p).status(Exit::Usage)?;
                Some(toml::from_str::<toml::Table>(&text).status(Exit::Usage)?)
            }
            None => None,
        };
        run(&self, overlay.as_ref())
    }
}

fn run(args: &ExperimentArgs, overlay: Option<&toml::Table>) -> Result<(), Failure> {
    let mut specs = Vec::new();
    for (stem, s) in scenarios(args)? {
        let seeds = if args.seed.is_empty() { vec![s.seed] } else { args.seed.clone() };
        let navigator = s
            .navigator_config(overlay)
            .map_err(|e| anyhow::anyhow!("{stem}: the navigator's configuration: {e}"))
            .status(Exit::Usage)?;
        for &calibration in &args.calibration_error {
            // the vehicle as built; the navigator keeps what its configuration says
            let mut built = s.clone();
            calibration.apply(&mut built);
            let label = match calibration {
                Calibration::None => stem.clone(),
                c => format!("{stem}+{c}"),
            };
            for &seed in &seeds {
                for &method in &args.methods {
                    let mut scenario = built.clone();
                    scenario.seed = seed;
                    let mut spec =
                        RunSpec { label: label.clone(), navigator: navigator.clone(), scenario, method, record: None };
                    // a seed, method or error set named twice is one run (its folder is one)
                    if specs.iter().any(|p: &RunSpec| p.dir_name() == spec.dir_name()) {
                        continue;
                    }
                    if args.record {
                        spec.record = Some(args.out.join(spec.dir_name()).join("recording"));
                    }
                    specs.push(spec);
                }
            }
        }
    }
    // no report is a scenario: checked with every command's paths (`Command::paths`)
    let out = &args.out;
    let jobs = args.jobs.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()), |j| j as usize);
    let (n, threads) = (specs.len(), jobs.min(specs.len()));
    let plural = |k: usize| if k == 1 { "" } else { "s" };
    eprintln!("experiment: {n} run{} on {threads} thread{} into {}", plural(n), plural(threads), out.display());
    let settings = LoopSettings {
        odometer_latency: Duration::from_millis(args.odometer_latency_ms),
        max_duration_s: args.duration,
        record: None,
    };
    let started = Instant::now();
    let last = Mutex::new(Vec::<Instant>::new());
    let runs = run_all(&specs, &settings, jobs, &|p| {
        let Ok(mut last) = last.lock() else { return };
        if last.len() < p.of {
            last.resize(p.of, started);
        }
        if last[p.index].elapsed() >= Duration::from_secs(10) || p.progress.simulated_s == 0.0 {
            last[p.index] = Instant::now();
            eprintln!(
                "  [{}/{}] {}: {:6.0} s simulated, {:6.1} of {:.1} m ({:.0} s elapsed)",
                p.index + 1,
                p.of,
                p.name,
                p.progress.simulated_s,
                p.progress.progress_m,
                p.progress.route_length_m,
                started.elapsed().as_secs_f64()
            );
        }
    })
    .status(Exit::Failed)?;
    let mut metrics = Vec::new();
    for (spec, r) in specs.iter().zip(&runs) {
        write_run(&out.join(spec.dir_name()), r, spec.scenario.start_unix_s).status(Exit::Failed)?;
        let install = orchard_nav::sim::calibration::offsets(&spec.scenario, &spec.navigator);
        let m = RunMetrics::of(&spec.label, r, install);
        let ms = {
            let mut v = r.odometer_ms.clone();
            v.sort_by(f64::total_cmp);
            let q = |f: f64| v.get(((v.len() as f64 - 1.0) * f).round() as usize).copied();
            (q(0.5), q(0.99))
        };
        eprintln!(
            "  {}: {:?} after {:.0} s simulated in {:.0} s; {} IMU sentences taken{}",
            spec.dir_name(),
            r.outcome,
            r.simulated_s,
            r.wall_s,
            r.imu_used,
            match ms {
                (Some(a), Some(b)) => format!("; odometer {a:.1} ms median, {b:.1} ms p99 per scan"),
                _ => String::new(),
            }
        );
        metrics.push(m);
    }
    // figures per scenario and seed, every method in each
    let mut groups: Vec<(String, u64)> = specs.iter().map(|s| (s.label.clone(), s.scenario.seed)).collect();
    groups.dedup();
    for (label, seed) in &groups {
        let group: Vec<_> = specs
            .iter()
            .zip(&runs)
            .filter(|(s, _)| &s.label == label && s.scenario.seed == *seed)
            .map(|(_, r)| r)
            .collect();
        for (name, svg) in figures(label, *seed, &group) {
            write_atomic(&out.join(name), svg.as_bytes()).status(Exit::Failed)?;
        }
    }
    let md = report_md(&metrics, "orchard-nav experiment");
    write_atomic(&out.join(REPORT_MD), md.as_bytes()).status(Exit::Failed)?;
    let json = serde_json::to_string_pretty(&metrics).unwrap_or_default() + "\n";
    write_atomic(&out.join(REPORT_JSON), json.as_bytes()).status(Exit::Failed)?;
    outln!("{md}");
    eprintln!("experiment: done in {:.0} s", started.elapsed().as_secs_f64());
    Ok(())
}
