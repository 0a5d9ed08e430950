//! The daemon (`orchard-nav run`): the navigator wired to the devices, and its view for Foxglove.

pub mod view;
