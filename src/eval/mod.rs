//! Evaluation: the paper's metrics computed the way the paper means them (and RMSE computed right),
//! step-response figures, and SVG plots for the reports.

pub mod metrics;
pub mod report;
pub mod svg;
pub mod trajectory;
pub mod tum;
