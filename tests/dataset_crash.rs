//! Crash safety for real: SIGKILL mid-episode keeps every finished demo and leaves a file that
//! h5py opens; a full (tmpfs) or unwritable disk gives a clear error before anything is lost.

mod dataset_common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use dataset_common::{env_args, episode, run_checker, scratch_dir};
use ds4d::record::dataset::{DatasetError, DatasetWriter, WriterOptions, preflight, read_summary};

const CHILD_ENV: &str = "DS4D_DATASET_TEST_CHILD";

/// Child process: writes 30-step episodes forever, announcing on stdout when an episode starts
/// and when a demo is durable.
#[test]
fn child_writer() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut writer = DatasetWriter::open_or_create(Path::new(&path), &env_args()).unwrap();
    for seed in 0.. {
        println!("started {seed}");
        let e = episode(seed, 30, true);
        // the operator's part of an episode takes time; the process is killed during it
        std::thread::sleep(Duration::from_millis(150));
        let name = writer.write_demo(&e).unwrap();
        println!("durable {name}");
    }
}

fn spawn_child(path: &Path) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_writer",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn sigkill_mid_episode_loses_only_that_episode() {
    let dir = scratch_dir("sigkill");
    let path = dir.join("crash.hdf5");
    let mut durable_total = 0;
    for round in 0..4 {
        let mut child = spawn_child(&path);
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let mut durable = Vec::new();
        // let it finish 1 + round demos, then kill it 50 ms into the next episode
        let mut started = 0;
        for line in lines.by_ref() {
            let line = line.unwrap();
            // the harness prints "test child_writer ... " before the child's first line
            if let Some(at) = line.find("durable ") {
                durable.push(line[at + "durable ".len()..].to_string());
            }
            if line.contains("started ") {
                started += 1;
                if started == 2 + round {
                    break;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
        // SIGKILL: no destructor, no flush
        child.kill().unwrap();
        child.wait().unwrap();
        durable_total += durable.len();
        assert_eq!(durable.len(), 1 + round, "round {round}: {durable:?}");
        let report = run_checker(&path, true);
        let demos = report["demos"].as_array().unwrap().len();
        assert_eq!(
            demos, durable_total,
            "round {round}: every durable demo is in the file"
        );
    }
    let summary = read_summary(&path).unwrap();
    assert_eq!(summary.demos.len(), 1 + 2 + 3 + 4);
    assert_eq!(summary.total, 30 * 10);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Runs this test binary's `full_disk_child` inside a private mount namespace with a small
/// tmpfs at `mount_point`.
#[test]
fn full_disk_and_unwritable_paths_give_clear_errors_and_keep_the_file() {
    let binary = std::env::current_exe().unwrap();
    let mount_point = scratch_dir("tmpfs");
    let script = format!(
        "mount -t tmpfs -o size=3m tmpfs {mp} && mkdir {mp}/ro && mount -t tmpfs -o size=1m,ro tmpfs {mp}/ro && exec {bin} --exact full_disk_child --nocapture --test-threads 1",
        mp = mount_point.display(),
        bin = binary.display()
    );
    let out = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .env("DS4D_FULL_DISK_DIR", &mount_point)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "child failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("full-disk checks passed"), "{stdout}");
    std::fs::remove_dir_all(&mount_point).unwrap();
}

#[test]
fn full_disk_child() {
    let Ok(dir) = std::env::var("DS4D_FULL_DISK_DIR") else {
        return;
    };
    let dir = PathBuf::from(dir);
    // before the operator starts: a 3 MiB disk cannot hold the 64 MiB reserve
    let err = preflight(&dir.join("lift.hdf5"), 0).unwrap_err();
    assert!(matches!(err, DatasetError::NoSpace { .. }), "{err}");
    assert!(err.to_string().contains("not enough free space"), "{err}");
    // a read-only folder and a missing folder
    let err = preflight(&dir.join("ro/lift.hdf5"), 0).unwrap_err();
    assert!(err.to_string().contains("not writable"), "{err}");
    let err = preflight(&dir.join("missing/lift.hdf5"), 0).unwrap_err();
    assert!(err.to_string().contains("does not exist"), "{err}");
    // with the reserve lowered, demos go in until the disk is full; the one that does not fit
    // is refused whole, earlier ones stay readable
    let path = dir.join("small.hdf5");
    let options = WriterOptions {
        image_compression_level: 0,
        min_free_bytes: 0,
    };
    let mut writer = DatasetWriter::open_or_create_with(&path, &env_args(), options).unwrap();
    let mut written = 0;
    let mut refused = None;
    for seed in 0..40 {
        match writer.write_demo(&episode(seed, 20, true)) {
            Ok(_) => written += 1,
            Err(e) => {
                refused = Some(e.to_string());
                break;
            }
        }
    }
    let refused = refused.expect("the disk fills up");
    assert!(refused.contains("not enough free space"), "{refused}");
    assert!(written >= 2, "{written} demos fit");
    let summary = read_summary(&path).unwrap();
    assert_eq!(summary.demos.len(), written);
    println!("wrote {written} demos, then: {refused}");
    println!("full-disk checks passed");
}
