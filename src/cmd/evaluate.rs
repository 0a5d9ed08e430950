//! `orchard-nav evaluate TRUTH EST`: an estimated TUM trajectory against the truth.

use anyhow::Context as _;
use std::path::Path;

use orchard_nav::eval::{trajectory, tum};

use super::outln;
use crate::cli::{EvaluateArgs, Exit, Failure, Status};

fn read(p: &Path) -> Result<Vec<tum::TumPose>, Failure> {
    let text =
        std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display())).status(Exit::BadInput)?;
    let mut poses = tum::parse(&text, &p.display().to_string()).status(Exit::BadInput)?;
    poses.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(poses)
}

pub fn run(args: &EvaluateArgs) -> Result<(), Failure> {
    let EvaluateArgs { truth, estimate, segment, json } = args;
    let segment = *segment;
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
