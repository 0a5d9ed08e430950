//! `orchard-nav evaluate TRUTH EST`: an estimated TUM trajectory against the truth.

use anyhow::Context as _;
use clap::Args;
use std::path::{Path, PathBuf};

use orchard_nav::eval::{trajectory, tum};

use super::common::{Command, Paths, outln, refuse_config};
use super::parse::above;
use crate::exit::{Exit, Failure, Status};

/// Compare an estimated trajectory with the truth (both TUM, e.g. `odometry`'s output and a
/// recording's truth_lidar.tum): the estimate's first pose is put on the truth's, then position
/// errors (APE), drift at the end in % of the distance, and relative error over segments.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The true trajectory (TUM; `-`: standard input).
    pub truth: PathBuf,
    /// The estimate (TUM), in its own frame (`-`: standard input).
    pub estimate: PathBuf,
    /// Segment length of the relative error (m, above 0).
    #[arg(long, default_value_t = 10.0, value_parser = segment_m)]
    pub segment: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn segment_m(s: &str) -> Result<f64, String> {
    above(s, 0.0, 1e6, "metres")
}

/// A TUM file, or standard input for `-`, streamed.
fn read(p: &Path) -> Result<Vec<tum::TumPose>, Failure> {
    let name = p.display().to_string();
    let mut poses = if p == Path::new("-") {
        tum::read(std::io::stdin().lock(), "<stdin>").status(Exit::BadInput)?
    } else {
        let f = std::fs::File::open(p).with_context(|| format!("cannot read {name}")).status(Exit::BadInput)?;
        tum::read(std::io::BufReader::new(f), &name).status(Exit::BadInput)?
    };
    poses.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(poses)
}

impl Command for EvaluateArgs {
    fn paths(&self) -> Paths {
        Paths { files: vec![self.truth.clone(), self.estimate.clone()], ..Paths::default() }
    }

    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        refuse_config(config, "evaluate", "it compares two trajectories and has no setting")?;
        run(&self)
    }
}

fn run(args: &EvaluateArgs) -> Result<(), Failure> {
    let EvaluateArgs { truth, estimate, segment, json } = args;
    let segment = *segment;
    if truth == estimate && truth.as_path() == Path::new("-") {
        return Err(anyhow::anyhow!("only one of TRUTH and EST can be standard input")).status(Exit::Usage);
    }
    let (t, e) = (read(truth)?, read(estimate)?);
    let f = trajectory::compare(&t, &e, segment)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "fewer than two poses of {} fall within the time span of {}",
                estimate.display(),
                truth.display()
            )
        })
        .status(Exit::BadInput)?;
    if *json {
        outln!("{}", serde_json::to_string(&f).status(Exit::Failed)?);
    } else {
        outln!("{} poses over {:.1} s, {:.2} m travelled", f.poses, f.duration_s, f.distance_m);
        outln!(
            "position error: mean {:.3} m, RMSE {:.3} m, max {:.3} m; at the end {:.3} m = {:.2} % of the distance",
            f.ape_m.mean_abs,
            f.ape_m.rmse,
            f.ape_m.max_abs,
            f.final_error_m,
            f.drift_percent
        );
        if let (Some(m), Some(x)) = (f.rpe_mean_percent, f.rpe_max_percent) {
            outln!("relative error over {} m segments: mean {:.2} %, max {:.2} %", f.segment_m, m, x);
        }
    }
    Ok(())
}
