//! Tasks as data: task files (TOML, docs/task-format.md) -> validated `TaskSpec`s with object
//! placement, success checks, staged rewards and the `object` observation, evaluated against
//! a `TaskScene` the simulator implements.
//!
//! ```text
//! tasks/*.toml --parse (serde, unknown fields refused)--> file::TaskFile
//!              --compile (names resolved, numbers checked)--> TaskSpec
//! TaskSpec + seed --sample_layout--> Layout (sizes, start poses)
//! TaskSpec + &impl TaskScene --> is_success, reward, object_observation
//! ```

mod compile;
mod error;
mod eval;
pub mod file;
mod placement;
mod scene;
mod spec;

use std::path::Path;

pub use error::{PlacementError, TaskError};
pub use eval::{RewardShaping, StageValues, SuccessTracker};
pub use placement::{
    Layout, MAX_PLACEMENT_ATTEMPTS, PlacedObject, UniformSource, horizontal_radius_m,
    sample_layout, z_extent_m,
};
pub use scene::TaskScene;
pub use spec::*;

/// A task shipped with ds4d, compiled into the binary.
#[derive(Debug, Clone, Copy)]
pub struct BuiltinTask {
    pub name: &'static str,
    /// Its path in the repository.
    pub path: &'static str,
    pub source: &'static str,
}

const BUILTIN_TASKS: [BuiltinTask; 6] = [
    BuiltinTask {
        name: "lift",
        path: "tasks/lift.toml",
        source: include_str!("../../tasks/lift.toml"),
    },
    BuiltinTask {
        name: "stack",
        path: "tasks/stack.toml",
        source: include_str!("../../tasks/stack.toml"),
    },
    BuiltinTask {
        name: "pick_place_can",
        path: "tasks/pick_place_can.toml",
        source: include_str!("../../tasks/pick_place_can.toml"),
    },
    BuiltinTask {
        name: "nut_assembly_square",
        path: "tasks/nut_assembly_square.toml",
        source: include_str!("../../tasks/nut_assembly_square.toml"),
    },
    BuiltinTask {
        name: "nut_assembly_round",
        path: "tasks/nut_assembly_round.toml",
        source: include_str!("../../tasks/nut_assembly_round.toml"),
    },
    BuiltinTask {
        name: "door",
        path: "tasks/door.toml",
        source: include_str!("../../tasks/door.toml"),
    },
];

/// The tasks shipped in tasks/, embedded in the binary.
pub fn builtin_tasks() -> &'static [BuiltinTask] {
    &BUILTIN_TASKS
}

/// Loads a shipped task by name (`lift`, `stack`, `pick_place_can`, `nut_assembly_square`,
/// `nut_assembly_round`, `door`).
pub fn load_builtin(name: &str) -> Result<TaskSpec, TaskError> {
    let task = BUILTIN_TASKS
        .iter()
        .find(|t| t.name == name)
        .ok_or_else(|| TaskError::UnknownBuiltin {
            name: name.to_string(),
            known: BUILTIN_TASKS.iter().map(|t| t.name).collect(),
        })?;
    parse_task(task.source, task.path)
}

/// A shipped task by name, or else a task file by path (the `--task` argument of every command,
/// and `ds4d.Env(task)` in Python). A name that is neither is `UnknownBuiltin`.
pub fn load_builtin_or_file(task: &str) -> Result<TaskSpec, TaskError> {
    if BUILTIN_TASKS.iter().any(|t| t.name == task) || !Path::new(task).exists() {
        return load_builtin(task);
    }
    load_task(task)
}

/// Loads a user's task file.
pub fn load_task(path: impl AsRef<Path>) -> Result<TaskSpec, TaskError> {
    let path = path.as_ref();
    let label = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TaskError::Io {
        file: label.clone(),
        source,
    })?;
    parse_task(&text, &label)
}

/// Parses and validates task-file text; `file` names it in errors.
pub fn parse_task(text: &str, file: &str) -> Result<TaskSpec, TaskError> {
    let parsed = parse_file(text, file)?;
    compile::compile(file, parsed)
}

/// The 1-based line of `text` at which a parser's error `span` starts (TOML files: task files,
/// study files).
pub fn line_of_span(text: &str, span: Option<std::ops::Range<usize>>) -> Option<usize> {
    span.map(|s| {
        let end = s.start.min(text.len());
        text.as_bytes()[..end]
            .iter()
            .filter(|b| **b == b'\n')
            .count()
            + 1
    })
}

/// Parses task-file text without validating it.
pub fn parse_file(text: &str, file: &str) -> Result<file::TaskFile, TaskError> {
    let line_of = |span| line_of_span(text, span);
    let deserializer = toml::Deserializer::parse(text).map_err(|e| TaskError::Parse {
        file: file.to_string(),
        field: String::new(),
        line: line_of(e.span()),
        message: e.message().to_string(),
    })?;
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        TaskError::Parse {
            file: file.to_string(),
            field: if field == "." { String::new() } else { field },
            line: line_of(inner.span()),
            message: inner.message().to_string(),
        }
    })
}
