//! One error type for the whole core. Every message is one line; errors about a file name it.

use std::path::{Path, PathBuf};

/// What went wrong, as one line of text fit for a terminal.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A problem with data that has no file attached yet (parsers of in-memory bytes return
    /// this; [`Error::in_file`] attaches the file).
    #[error("{0}")]
    Invalid(String),
    /// A problem with a named file or directory.
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An error about data not yet tied to a file.
    pub fn invalid(message: impl Into<String>) -> Self {
        Error::Invalid(message.into())
    }

    /// An error about `path`.
    pub fn file(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::File {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// Attach `path` to an error that has no file yet; an error that already names a file
    /// keeps its own.
    pub fn in_file(self, path: impl AsRef<Path>) -> Self {
        match self {
            Error::Invalid(message) => Error::file(path, message),
            other => other,
        }
    }

    /// An I/O error on `path`, with the OS's reason.
    pub fn io(path: impl AsRef<Path>, err: std::io::Error) -> Self {
        Error::file(path, err.to_string())
    }
}

/// Parse TOML into `T`; a syntax or schema error becomes one line naming the line and
/// showing it (toml's own messages span several lines with a source excerpt).
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| {
        let at = e
            .span()
            .map(|s| {
                let start = s.start.min(text.len());
                let line = text[..start].matches('\n').count() + 1;
                let content = text.lines().nth(line - 1).unwrap_or("").trim();
                let content: String = content.chars().take(60).collect();
                format!("line {line} `{content}`: ")
            })
            .unwrap_or_default();
        Error::invalid(format!("{at}{}", e.message().trim()))
    })
}

/// Shorthand for `Err(Error::invalid(format!(...)))`.
#[macro_export]
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::Error::invalid(format!($($arg)*)))
    };
}
