//! The exit status of every command, and an error that carries the status it ends the process with.
//! Every command returns `Result<(), Failure>`; `cli` prints the error once, with its causes, and
//! exits with its status.

/// The exit status of every command (the README's table; the CLI tests hold it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// 0: done.
    Ok = 0,
    /// 1: failed while running (I/O, a device, a write).
    Failed = 1,
    /// 2: bad usage or configuration (an option, a config or scenario file).
    Usage = 2,
    /// 3: bad input data (a row, a record, a file that holds nothing usable).
    BadInput = 3,
}

impl Exit {
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// An error with the exit status it should end the process with.
pub struct Failure {
    pub status: Exit,
    pub error: anyhow::Error,
}

impl Failure {
    /// A usage error (exit 2) of one message.
    pub fn usage(message: String) -> Failure {
        Failure { status: Exit::Usage, error: anyhow::anyhow!(message) }
    }
}

/// Attaches an exit status to an error.
pub trait Status<T> {
    fn status(self, status: Exit) -> Result<T, Failure>;
}

impl<T, E: Into<anyhow::Error>> Status<T> for Result<T, E> {
    fn status(self, status: Exit) -> Result<T, Failure> {
        self.map_err(|e| Failure { status, error: e.into() })
    }
}

/// An error and its causes, each said once: a cause whose text the message already holds (an error
/// that prints its source, wrapped by one that does too) is not repeated.
pub fn describe(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let c = cause.to_string();
        if text.contains(&c) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&c);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_chain_says_each_cause_once() {
        #[derive(Debug, thiserror::Error)]
        #[error("row 2: {0}")]
        struct Row(#[source] std::io::Error);
        let e = anyhow::Error::from(Row(std::io::Error::other("latitude 91° is outside [-90°, 90°]")))
            .context("cannot read x.csv");
        assert_eq!(describe(&e), "cannot read x.csv: row 2: latitude 91° is outside [-90°, 90°]");
    }
}
