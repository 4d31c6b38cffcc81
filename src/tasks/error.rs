//! `TaskError`: why a task file was refused, naming the file, the field and the problem.

use std::fmt;

/// A task file that could not be read, parsed or validated.
///
/// Every variant names the file (`file`: the path given, or `tasks/<name>.toml` for a shipped
/// task) and,
/// where one applies, the field as a path such as `objects[1].geoms[0].half_size_m`.
#[derive(Debug)]
pub enum TaskError {
    /// The file could not be read from disk.
    Io {
        file: String,
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a value has the wrong type or an unknown name.
    Parse {
        file: String,
        /// Field path (`objects[0].geoms[0].kind`); empty for a syntax error.
        field: String,
        /// 1-based line of the offending text, when the parser reported one.
        line: Option<usize>,
        message: String,
    },
    /// The file parsed but its content is inconsistent (a negative size, an unknown name, ...).
    Invalid {
        file: String,
        field: String,
        message: String,
    },
    /// No shipped task has this name.
    UnknownBuiltin {
        name: String,
        known: Vec<&'static str>,
    },
}

impl TaskError {
    /// The file the error is about (`tasks/<name>.toml` for shipped tasks).
    pub fn file(&self) -> &str {
        match self {
            TaskError::Io { file, .. }
            | TaskError::Parse { file, .. }
            | TaskError::Invalid { file, .. } => file,
            TaskError::UnknownBuiltin { name, .. } => name,
        }
    }

    /// The field path the error is about; empty when the whole file is at fault.
    pub fn field(&self) -> &str {
        match self {
            TaskError::Parse { field, .. } | TaskError::Invalid { field, .. } => field,
            TaskError::Io { .. } | TaskError::UnknownBuiltin { .. } => "",
        }
    }
}

impl fmt::Display for TaskError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TaskError::Io { file, source } => {
                write!(f, "{file}: cannot read the task file: {source}")
            }
            TaskError::Parse {
                file,
                field,
                line,
                message,
            } => {
                write!(f, "{file}")?;
                if let Some(line) = line {
                    write!(f, ":{line}")?;
                }
                if field.is_empty() {
                    write!(f, ": {message}")
                } else {
                    write!(f, ": field `{field}`: {message}")
                }
            }
            TaskError::Invalid {
                file,
                field,
                message,
            } => write!(f, "{file}: field `{field}`: {message}"),
            TaskError::UnknownBuiltin { name, known } => {
                write!(
                    f,
                    "no task `{name}`: not a built-in task (known: {}) and not a task file",
                    known.join(", ")
                )
            }
        }
    }
}

impl std::error::Error for TaskError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TaskError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// A layout that could not be sampled: the placement retries ran out.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementError {
    pub object: String,
    pub attempts: u32,
}

impl fmt::Display for PlacementError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "could not place object `{}` without overlapping the objects placed before it ({} attempts)",
            self.object, self.attempts
        )
    }
}

impl std::error::Error for PlacementError {}
