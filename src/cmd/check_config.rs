//! `orchard-nav check-config [FILE]`: validate a configuration and print it with every default filled in.

use anyhow::Context as _;
use clap::Args;
use std::path::{Path, PathBuf};

use orchard_nav::config::Config;

use super::common::{Command, outln};
use crate::exit::{Exit, Failure, Status};

/// Validate a configuration file and print it with every default filled in.
///
/// An error names the file, line and column, the key, what was found and what was expected, and
/// exits with status 2.
#[derive(Debug, Args)]
pub struct CheckConfigArgs {
    /// The file to check (default: ./config.toml).
    pub file: Option<PathBuf>,
}

impl Command for CheckConfigArgs {
    /// `check-config FILE` checks FILE; `check-config --config FILE` too.
    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(self.file.as_deref().or(config))
    }
}

fn run(file: Option<&Path>) -> Result<(), Failure> {
    let file = file.map_or_else(|| PathBuf::from("config.toml"), Path::to_owned);
    let config = Config::load(&file).status(Exit::Usage)?;
    let text = toml::to_string(&config).context("cannot print the configuration").status(Exit::Failed)?;
    outln!("# {}: valid; every key with its value, defaults filled in\n{text}", file.display());
    Ok(())
}
