//! Shared by the tests that run the `ds4d` binary: run it and read its exit code, output and
//! JSON report.

#![allow(dead_code)]

use std::process::Command;

/// Runs `command` to the end: exit code (-1 when killed by a signal), stdout, stderr.
pub fn output(command: &mut Command) -> (i32, String, String) {
    let out = command.output().expect("ds4d runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// The `ds4d` binary this test build made, with `args`.
pub fn ds4d_command(args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_ds4d"));
    command.args(args);
    command
}

/// Runs `ds4d ARGS`: exit code, stdout, stderr.
pub fn ds4d(args: &[&str]) -> (i32, String, String) {
    output(&mut ds4d_command(args))
}

/// A `--json` report, or a panic that shows what was printed instead.
pub fn json(stdout: &str) -> serde_json::Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}
