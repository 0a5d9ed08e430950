//! The `orchard-nav` binary: `cli` holds the command line and the exit status, `cmd` one file per
//! command.

mod cli;
mod cmd;

fn main() -> std::process::ExitCode {
    cli::main()
}
