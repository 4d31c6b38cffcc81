//! `ds4d bench export`: `ds4d dataset export --format lerobot` against LeRobot's own writer
//! (`benches/peers/lerobot_writer.py`: `LeRobotDataset.create` + `add_frame` + `save_episode` +
//! `finalize`, fed the same frames from memory), timed in the same run under `--lerobot-python`.
//! Samples alternate (ds4d, LeRobot, ds4d, ...) so machine load hits both; the speedup is the
//! median of the per-pair ratios. ds4d's time includes reading the HDF5 file; LeRobot's does not.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::record::lerobot::{ExportError, ExportOptions, export};

const LEROBOT_PEER_SCRIPT: &str = include_str!("../../benches/peers/lerobot_writer.py");

#[derive(Debug, thiserror::Error)]
pub enum ExportBenchError {
    #[error(transparent)]
    Export(#[from] ExportError),
    #[error("{python}: {message}")]
    Peer { python: String, message: String },
    #[error("{0}")]
    Io(String),
}

/// What `ds4d bench export` measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportBench {
    pub file: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub samples: usize,
    pub ds4d_frames_per_s: Vec<f64>,
    pub ds4d_frames_per_s_median: f64,
    /// Empty without a LeRobot interpreter.
    pub lerobot_frames_per_s: Vec<f64>,
    pub lerobot_frames_per_s_median: Option<f64>,
    pub pair_speedups: Vec<f64>,
    pub speedup_median: Option<f64>,
    pub lerobot_version: Option<String>,
    pub target_speedup: f64,
    /// How the cameras were stored: "h264" (both writers encode H.264 video) or "png".
    pub images: String,
}

/// One run of LeRobot's writer; (frames, seconds, lerobot's version).
fn lerobot_sample(
    python: &Path,
    file: &Path,
    out: &Path,
    options: &ExportOptions,
) -> Result<(usize, f64, String), ExportBenchError> {
    let name = python.display().to_string();
    let peer = |message: String| ExportBenchError::Peer {
        python: name.clone(),
        message,
    };
    let output = Command::new(python)
        .arg("-c")
        .arg(LEROBOT_PEER_SCRIPT)
        .arg(file)
        .arg(out)
        .arg(options.fps.to_string())
        .arg(&options.task_description)
        .arg(if options.video.is_some() {
            "h264"
        } else {
            "none"
        })
        .env("HF_HUB_OFFLINE", "1")
        .output()
        .map_err(|e| peer(e.to_string()))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let tail: String = stderr
            .lines()
            .rev()
            .take(8)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n");
        return Err(peer(format!("LeRobot's writer failed: {tail}")));
    }
    let report: serde_json::Value = stdout
        .lines()
        .rev()
        .find_map(|line| serde_json::from_str(line).ok())
        .ok_or_else(|| peer(format!("no report in: {stdout}")))?;
    let frames = report["frames"].as_u64().unwrap_or(0) as usize;
    let seconds = report["write_s"].as_f64().unwrap_or(f64::NAN);
    let version = report["lerobot"].as_str().unwrap_or("?").to_string();
    Ok((frames, seconds, version))
}

/// Exports `file` `samples` times, alternating with LeRobot's writer under `python` when given.
pub fn run(
    file: &Path,
    python: Option<&Path>,
    samples: usize,
    options: &ExportOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<ExportBench, ExportBenchError> {
    let samples = samples.max(1);
    let scratch = std::env::temp_dir().join(format!("ds4d-bench-export-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(|e| ExportBenchError::Io(e.to_string()))?;
    let result = (|| {
        let mut bench = ExportBench {
            file: file.to_path_buf(),
            episodes: 0,
            frames: 0,
            samples,
            ds4d_frames_per_s: Vec::new(),
            ds4d_frames_per_s_median: f64::NAN,
            lerobot_frames_per_s: Vec::new(),
            lerobot_frames_per_s_median: None,
            pair_speedups: Vec::new(),
            speedup_median: None,
            lerobot_version: None,
            target_speedup: 5.0,
            images: if options.video.is_some() {
                "h264"
            } else {
                "png"
            }
            .into(),
        };
        let options = ExportOptions {
            overwrite: true,
            ..options.clone()
        };
        for sample in 0..samples {
            let out = scratch.join("ds4d");
            let report = export(file, &out, &options, |_, _| {})?;
            let _ = std::fs::remove_dir_all(&out);
            bench.episodes = report.episodes;
            bench.frames = report.frames;
            bench.ds4d_frames_per_s.push(report.frames_per_s);
            if let Some(python) = python {
                let out = scratch.join("lerobot");
                let _ = std::fs::remove_dir_all(&out);
                let (frames, seconds, version) = lerobot_sample(python, file, &out, &options)?;
                let _ = std::fs::remove_dir_all(&out);
                if frames != report.frames {
                    return Err(ExportBenchError::Peer {
                        python: python.display().to_string(),
                        message: format!("LeRobot wrote {frames} frames, ds4d {}", report.frames),
                    });
                }
                let rate = frames as f64 / seconds;
                bench.lerobot_frames_per_s.push(rate);
                bench.pair_speedups.push(report.frames_per_s / rate);
                bench.lerobot_version = Some(version);
            }
            progress(sample + 1, samples);
        }
        bench.ds4d_frames_per_s_median = super::median(&bench.ds4d_frames_per_s);
        if !bench.lerobot_frames_per_s.is_empty() {
            bench.lerobot_frames_per_s_median = Some(super::median(&bench.lerobot_frames_per_s));
            bench.speedup_median = Some(super::median(&bench.pair_speedups));
        }
        Ok(bench)
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

impl ExportBench {
    pub fn to_text(&self) -> String {
        let mut text = format!(
            "export to LeRobot v3.0 ({} episodes, {} frames, cameras as {}): ds4d {:.0} frames/s \
             (median of {})\n",
            self.episodes,
            self.frames,
            if self.images == "h264" {
                "H.264 video"
            } else {
                "PNG images"
            },
            self.ds4d_frames_per_s_median,
            self.samples
        );
        match (self.lerobot_frames_per_s_median, self.speedup_median) {
            (Some(lerobot), Some(speedup)) => text.push_str(&format!(
                "LeRobot {}'s writer, same frames, same run: {lerobot:.0} frames/s; ds4d {speedup:.1}x \
                 (median of the per-pair ratios {:?}; target {}x: {})\n",
                self.lerobot_version.as_deref().unwrap_or("?"),
                self.pair_speedups
                    .iter()
                    .map(|r| (r * 10.0).round() / 10.0)
                    .collect::<Vec<_>>(),
                self.target_speedup,
                if speedup >= self.target_speedup {
                    "met"
                } else {
                    "NOT met"
                }
            )),
            _ => text.push_str(
                "LeRobot not timed (no --lerobot-python / DS4D_LEROBOT_PYTHON): no ratio\n",
            ),
        }
        text
    }
}
