//! The operator window under a virtual X server (Xvfb, installed by scripts/install-deps.sh):
//! `ds4d view` opens a window, draws the scene and the overlay on lavapipe for a number of
//! frames and closes; refusals exit 2 with the reason.
#![cfg(feature = "gui")]

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// An Xvfb server on a display of its own, killed on drop.
struct VirtualDisplay {
    server: Child,
    display: String,
}

impl VirtualDisplay {
    fn start() -> VirtualDisplay {
        let number = 90 + std::process::id() % 400;
        let server = Command::new("Xvfb")
            .args([
                format!(":{number}").as_str(),
                "-screen",
                "0",
                "1280x800x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("Xvfb runs (scripts/install-deps.sh installs the xvfb package)");
        let socket = format!("/tmp/.X11-unix/X{number}");
        let deadline = Instant::now() + Duration::from_secs(10);
        while !Path::new(&socket).exists() {
            assert!(Instant::now() < deadline, "Xvfb :{number} did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        VirtualDisplay {
            server,
            display: format!(":{number}"),
        }
    }
}

impl Drop for VirtualDisplay {
    fn drop(&mut self) {
        let _ = self.server.kill();
        let _ = self.server.wait();
    }
}

fn ds4d(args: &[&str], display: Option<&str>) -> (i32, String, String) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_ds4d"));
    command.args(args).env_remove("WAYLAND_DISPLAY");
    match display {
        Some(display) => command.env("DISPLAY", display),
        None => command.env_remove("DISPLAY"),
    };
    let out = command.output().expect("ds4d runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn view_window_draws_frames_under_xvfb_and_refuses_clearly() {
    let x = VirtualDisplay::start();
    let (code, stdout, stderr) = ds4d(
        &[
            "view",
            "--task",
            "lift",
            "--pointing-cue",
            "--frames",
            "12",
            "--size",
            "640x360",
            "--json",
        ],
        Some(&x.display),
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(report["frames"], 12);
    assert_eq!(
        (report["width"].as_u64(), report["height"].as_u64()),
        (Some(640), Some(360))
    );
    assert!(report["seconds"].as_f64().unwrap() > 0.0);
    assert!(!stderr.contains("panicked"), "{stderr}");

    // an unknown camera is refused before a window opens
    let (code, _, stderr) = ds4d(
        &["view", "--task", "lift", "--camera", "sideview"],
        Some(&x.display),
    );
    assert_eq!(code, 2);
    assert!(stderr.contains("unknown camera `sideview`"), "{stderr}");

    // no display at all: a clear error, exit 2
    let (code, _, stderr) = ds4d(&["view", "--task", "lift", "--frames", "1"], None);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("cannot open a window"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
