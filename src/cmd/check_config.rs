//! `orchard-nav check-config [FILE]`: validate a configuration and print it with every default filled in.

use anyhow::Context as _;
use std::path::{Path, PathBuf};

use orchard_nav::config::Config;

use super::outln;
use crate::cli::{Exit, Failure, Status};

pub fn run(file: Option<&Path>) -> Result<(), Failure> {
    let file = file.map_or_else(|| PathBuf::from("config.toml"), Path::to_owned);
    let config = Config::load(&file).status(Exit::Usage)?;
    let text = toml::to_string(&config).context("cannot print the configuration").status(Exit::Failed)?;
    outln!("# {}: valid; every key with its value, defaults filled in\n{text}", file.display());
    Ok(())
}
