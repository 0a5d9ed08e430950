//! The `orchard-nav` binary: see `cli` for the commands and exit status.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
