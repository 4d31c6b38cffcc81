//! h5py (PyPI) reads our robomimic HDF5 files the way robomimic does, and appending continues
//! the numbering. (Crash and disk-full behaviour: tests/dataset_crash.rs, a separate binary, since
//! its child processes would inherit this process's open HDF5 file descriptors and locks.)

mod dataset_common;

use dataset_common::{env_args, episode, run_checker, scratch_dir};
use ds4d::record::Rejection;
use ds4d::record::dataset::{DatasetWriter, read_summary};

#[test]
fn h5py_reads_every_key_robomimic_needs_and_appending_continues_numbering() {
    let dir = scratch_dir("h5py");
    let path = dir.join("lift.hdf5");
    let mut writer = DatasetWriter::open_or_create(&path, &env_args()).unwrap();
    for seed in 0..3 {
        assert_eq!(
            writer
                .write_demo(&episode(seed, 12 + seed as usize, true))
                .unwrap(),
            format!("demo_{seed}")
        );
    }
    let mut failed = episode(9, 5, true);
    failed.success = false;
    writer
        .write_rejected(
            &failed,
            &Rejection::Failed("timeout after 1000 steps".into()),
        )
        .unwrap();
    drop(writer);
    // a second session appends
    let mut writer = DatasetWriter::open_or_create(&path, &env_args()).unwrap();
    assert_eq!(writer.next_demo_name(), "demo_3");
    for seed in 3..12 {
        writer.write_demo(&episode(seed, 10, true)).unwrap();
    }
    let report = run_checker(&path, true);
    assert_eq!(report["env_name"], "Lift");
    assert_eq!(report["format_version"], "ds4d-robomimic-1");
    let demos: Vec<String> = serde_json::from_value(report["demos"].clone()).unwrap();
    // sorted by integer, as robomimic does: demo_10 after demo_9
    assert_eq!(
        demos,
        (0..12).map(|i| format!("demo_{i}")).collect::<Vec<_>>()
    );
    assert_eq!(report["total"], 12 + 13 + 14 + 9 * 10);
    assert_eq!(report["masks"]["valid"], serde_json::json!(["demo_9"]));
    assert_eq!(report["masks"]["train"].as_array().unwrap().len(), 11);
    assert_eq!(report["masks"]["20_percent"].as_array().unwrap().len(), 3);
    assert_eq!(report["rejected"]["attempt_0"], "timeout after 1000 steps");
    assert_eq!(
        report["first_action"],
        serde_json::json!([0.0, -0.5, 0.25, 0.0, 0.0, 0.0, -1.0])
    );
    assert_eq!(
        report["input_stream_columns"],
        serde_json::json!(["t_s", "x_m", "gripper_rad"])
    );
    let expected_checksum: i64 = (0..84 * 84 * 3 * 12)
        .map(|k| {
            let (step, pixel) = (k / (84 * 84 * 3), k % (84 * 84 * 3));
            ((pixel + step * 7) % 251) as i64
        })
        .sum();
    assert_eq!(report["first_image_checksum"], expected_checksum);
    let summary = read_summary(&path).unwrap();
    assert_eq!(summary.demos.len(), 12);
    assert_eq!(summary.rejected, 1);
    assert_eq!(summary.total, 129);
    assert_eq!(summary.masks["valid"], 1);
    std::fs::remove_dir_all(&dir).unwrap();
}
