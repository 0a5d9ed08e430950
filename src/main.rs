//! The `orchard-nav` binary: `cli` parses the command line and dispatches, `cmd` holds one file per
//! command, `exit` the exit status every command returns. Each uses only what is below it
//! (`tests/integration/layering.rs` holds this table too; all of them use the library):
//!
//! | binary module | may use |
//! |---|---|
//! | `cli` | cmd, exit |
//! | `cmd` | exit |
//! | `exit` | — |

mod cli;
mod cmd;
mod exit;

fn main() -> std::process::ExitCode {
    cli::main()
}
