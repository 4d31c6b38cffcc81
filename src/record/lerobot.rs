//! LeRobot v3.0 datasets from ds4d's robomimic files (`ds4d dataset export --format lerobot`),
//! written with the Apache Arrow `parquet` crate and read back by LeRobot's own
//! `LeRobotDataset` (tests/python/test_lerobot_export.py).
//!
//! Layout (LeRobot 0.4's): `meta/info.json` (`codebase_version` v3.0, fps, features with dtype,
//! shape and names, totals, splits, paths), `meta/stats.json` (min, max, mean, std, count and the
//! quantiles q01/q10/q50/q90/q99 of every feature over every frame, exact; images per channel,
//! shape (3, 1, 1), in [0, 1]), `meta/tasks.parquet` (indexed by the task string, as pandas
//! writes it), `meta/episodes/chunk-000/file-000.parquet` (one row an episode: its length, its
//! data file, its global index range, its own stats) and `data/chunk-CCC/file-FFF.parquet` (one
//! row a frame; a new file past 100 MB, episodes never split). Cameras are H.264 video
//! (`dtype` "video": `videos/<key>/chunk-CCC/file-FFF.mp4` through `video`, one file a camera
//! until it passes 200 MB, episodes one after another, each episode's `from_timestamp` and
//! `to_timestamp` from integer frame counts) or, without video, PNG (lossless) in the data files
//! (`dtype` "image"). `meta/ds4d_image_histograms.json` keeps every image feature's per-channel
//! pixel counts, so an append recomputes exact image statistics without decoding video.
//!
//! Features: `observation.state` (eef position, eef quaternion xyzw, the two finger joints),
//! `observation.environment_state` (the task's `object` vector), `observation.images.<camera>`
//! (`agentview`, `eye_in_hand`, when the file has images), `observation.sim_state` (the exact
//! simulator state, float64, so a LeRobot dataset can still be replayed in ds4d), `action` (the
//! normalised delta, 7), `next.reward`, `next.done`, `next.success` (the sparse reward reached 1)
//! and LeRobot's `timestamp` (`frame_index / fps`, computed from integers), `frame_index`,
//! `episode_index`, `index`, `task_index`.
//!
//! The dataset is written into a hidden sibling folder and renamed into place at the end, so a
//! crash mid-export leaves no folder that claims to be a complete dataset; an existing dataset
//! is refused unless `overwrite` (replaced) or `append`: a copy gets the new episodes in new
//! data files (indices continuing, a new task string added to the tasks), the episode table
//! extended, the statistics recomputed over every frame, old and new, and replaces it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use arrow_array::{
    ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Float64Array,
    Int64Array, LargeStringArray, ListArray, RecordBatch, StringArray, StructArray,
};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Fields, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::dataset::{self, DatasetError, StoredDemo};
use super::episode::Column;
use super::video::{self, H264Settings, Mp4Writer, VideoError};

pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder, data file size before a new file starts (LeRobot's defaults).
const CHUNKS_SIZE: usize = 1000;
const DATA_FILE_SIZE_IN_MB: usize = 100;
const VIDEO_FILE_SIZE_IN_MB: usize = 200;
const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("writing parquet {path}: {message}")]
    Parquet { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
    #[error("{0} already exists (--overwrite replaces it, --append adds to it)")]
    Exists(PathBuf),
    #[error(transparent)]
    Video(#[from] VideoError),
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn parquet_error(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Parquet {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// What the export writes besides the frames.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Frames per second (the control rate: 20 for ds4d's datasets).
    pub fps: u32,
    /// The task string every episode gets (`meta/tasks.parquet`, LeRobot's language prompt).
    pub task_description: String,
    pub robot_type: String,
    /// Replace a dataset at the destination.
    pub overwrite: bool,
    /// Add the episodes to a dataset ds4d exported there (episode and frame indices continue).
    pub append: bool,
    /// Cameras as H.264 MP4 files (`videos/`); None: PNG images in the data files.
    pub video: Option<H264Settings>,
}

/// What an export did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportReport {
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub data_files: usize,
    /// MP4 files written, over every camera (0 with `--video none`).
    pub video_files: usize,
    pub features: Vec<String>,
    pub bytes: u64,
    pub wall_s: f64,
    pub frames_per_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    F32,
    F64,
    Bool,
    I64,
    Image {
        height: usize,
        width: usize,
        channels: usize,
    },
}

impl Kind {
    fn dtype(self) -> &'static str {
        match self {
            Kind::F32 => "float32",
            Kind::F64 => "float64",
            Kind::Bool => "bool",
            Kind::I64 => "int64",
            Kind::Image { .. } => "image",
        }
    }
}

/// One LeRobot feature: its key, element type, width (values per frame) and names.
#[derive(Clone, Debug)]
struct Feature {
    key: String,
    kind: Kind,
    width: usize,
    names: Vec<String>,
    /// Shape (1,): a plain column, not a fixed-size list.
    scalar: bool,
    /// An image feature stored as video (`videos/<key>/...`), not in the data files.
    video: Option<VideoInfo>,
}

/// What `info.json` says of a video feature's stream.
#[derive(Clone, Debug, PartialEq)]
struct VideoInfo {
    fps: u32,
}

impl Feature {
    fn vector(key: &str, kind: Kind, names: Vec<String>) -> Self {
        Self {
            key: key.into(),
            kind,
            width: names.len(),
            names,
            scalar: false,
            video: None,
        }
    }

    fn scalar(key: &str, kind: Kind, name: &str) -> Self {
        Self {
            key: key.into(),
            kind,
            width: 1,
            names: vec![name.into()],
            scalar: true,
            video: None,
        }
    }

    fn shape(&self) -> Vec<usize> {
        match self.kind {
            Kind::Image {
                height,
                width,
                channels,
            } => vec![height, width, channels],
            _ => vec![self.width],
        }
    }

    fn info_json(&self) -> serde_json::Value {
        match (&self.video, self.kind) {
            (
                Some(info),
                Kind::Image {
                    height,
                    width,
                    channels,
                },
            ) => serde_json::json!({
                "dtype": "video",
                "shape": self.shape(),
                "names": self.names,
                "info": {
                    "video.height": height,
                    "video.width": width,
                    "video.codec": video::H264_CODEC,
                    "video.pix_fmt": video::PIXEL_FORMAT,
                    "video.is_depth_map": false,
                    "video.fps": info.fps,
                    "video.channels": channels,
                    "has_audio": false,
                },
            }),
            _ => serde_json::json!({
                "dtype": self.kind.dtype(),
                "shape": self.shape(),
                "names": self.names,
            }),
        }
    }

    /// The Hugging Face `datasets` feature (the data files' `huggingface` schema metadata).
    fn hf_json(&self) -> serde_json::Value {
        match self.kind {
            Kind::Image { .. } => serde_json::json!({"_type": "Image"}),
            _ if self.scalar => serde_json::json!({"dtype": self.kind.dtype(), "_type": "Value"}),
            _ => serde_json::json!({
                "feature": {"dtype": self.kind.dtype(), "_type": "Value"},
                "length": self.width,
                "_type": "List",
            }),
        }
    }

    fn arrow_type(&self) -> DataType {
        let element = match self.kind {
            Kind::F32 => DataType::Float32,
            Kind::F64 => DataType::Float64,
            Kind::Bool => DataType::Boolean,
            Kind::I64 => DataType::Int64,
            Kind::Image { .. } => return DataType::Struct(image_fields()),
        };
        if self.scalar {
            element
        } else {
            DataType::FixedSizeList(
                Arc::new(Field::new("element", element, true)),
                self.width as i32,
            )
        }
    }
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// One episode's frames, feature by feature (`features` order).
enum Values {
    /// F32, F64, Bool (0/1) and I64 values as f64, `width` per frame.
    Numbers(Vec<f64>),
    /// Raw pixels, `height * width * channels` per frame, rows top to bottom.
    Pixels(Vec<u8>),
}

/// A feature's statistics (over frames; images per channel in [0, 1]).
#[derive(Clone, Debug)]
struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
    count: usize,
    quantiles: Vec<Vec<f64>>,
}

/// numpy's default (linear) quantile of sorted values.
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let position = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (position.floor() as usize, position.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (position - lo as f64)
}

fn number_stats(values: &[f64], width: usize) -> Stats {
    let n = values.len() / width;
    let mut stats = Stats {
        min: Vec::with_capacity(width),
        max: Vec::with_capacity(width),
        mean: Vec::with_capacity(width),
        std: Vec::with_capacity(width),
        count: n,
        quantiles: vec![Vec::with_capacity(width); QUANTILES.len()],
    };
    let mut column = Vec::with_capacity(n);
    for d in 0..width {
        column.clear();
        column.extend((0..n).map(|k| values[k * width + d]));
        column.sort_by(f64::total_cmp);
        let mean = column.iter().sum::<f64>() / n as f64;
        let variance = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        stats.min.push(column[0]);
        stats.max.push(column[n - 1]);
        stats.mean.push(mean);
        stats.std.push(variance.sqrt());
        for (slot, (q, _)) in stats.quantiles.iter_mut().zip(QUANTILES) {
            slot.push(quantile_sorted(&column, q));
        }
    }
    stats
}

/// Per-channel value counts of 8-bit pixels.
fn histogram(pixels: &[u8], channels: usize, into: &mut [[u64; 256]]) {
    for pixel in pixels.chunks_exact(channels) {
        for (c, v) in pixel.iter().enumerate() {
            into[c][*v as usize] += 1;
        }
    }
}

/// Exact statistics of 8-bit values from their histogram, scaled to [0, 1].
fn histogram_stats(histograms: &[[u64; 256]], frames: usize) -> Stats {
    let mut stats = Stats {
        min: Vec::new(),
        max: Vec::new(),
        mean: Vec::new(),
        std: Vec::new(),
        count: frames,
        quantiles: vec![Vec::new(); QUANTILES.len()],
    };
    for h in histograms {
        let total: u64 = h.iter().sum();
        let value = |v: usize| v as f64 / 255.0;
        let nonzero = |v: &usize| h[*v] > 0;
        let min = (0..256).find(nonzero).unwrap_or(0);
        let max = (0..256).rev().find(nonzero).unwrap_or(0);
        let mean = (0..256).map(|v| h[v] as f64 * value(v)).sum::<f64>() / total as f64;
        let variance = (0..256)
            .map(|v| h[v] as f64 * (value(v) - mean).powi(2))
            .sum::<f64>()
            / total as f64;
        // the k-th smallest value (0-based) from the cumulative counts
        let order = |k: u64| {
            let mut seen = 0;
            for (v, count) in h.iter().enumerate() {
                seen += count;
                if seen > k {
                    return value(v);
                }
            }
            value(max)
        };
        stats.min.push(value(min));
        stats.max.push(value(max));
        stats.mean.push(mean);
        stats.std.push(variance.sqrt());
        for (slot, (q, _)) in stats.quantiles.iter_mut().zip(QUANTILES) {
            let position = q * (total - 1) as f64;
            let (lo, hi) = (position.floor() as u64, position.ceil() as u64);
            let (a, b) = (order(lo), order(hi));
            slot.push(a + (b - a) * (position - lo as f64));
        }
    }
    stats
}

impl Stats {
    /// `meta/stats.json`'s form: images nested (C, 1, 1), booleans' and integers' min and max
    /// in their own type.
    fn to_json(&self, kind: Kind) -> serde_json::Value {
        let list = |v: &[f64]| -> serde_json::Value {
            match kind {
                Kind::Image { .. } => v.iter().map(|x| serde_json::json!([[x]])).collect(),
                _ => serde_json::json!(v),
            }
        };
        let extreme = |v: &[f64]| -> serde_json::Value {
            match kind {
                Kind::Bool => serde_json::json!(v.iter().map(|x| *x != 0.0).collect::<Vec<_>>()),
                Kind::I64 => serde_json::json!(v.iter().map(|x| *x as i64).collect::<Vec<_>>()),
                _ => list(v),
            }
        };
        let mut out = serde_json::json!({
            "min": extreme(&self.min),
            "max": extreme(&self.max),
            "mean": list(&self.mean),
            "std": list(&self.std),
            "count": [self.count],
        });
        for (values, (_, name)) in self.quantiles.iter().zip(QUANTILES) {
            out[name] = list(values);
        }
        out
    }
}

/// ds4d's robomimic observation keys and LeRobot's image feature names.
fn image_feature_key(obs_key: &str) -> Option<String> {
    let camera = obs_key.strip_suffix("_image")?;
    let camera = camera.strip_prefix("robot0_").unwrap_or(camera);
    Some(format!("observation.images.{camera}"))
}

fn low_dim<'a>(demo: &'a StoredDemo, key: &str, width: usize) -> Result<&'a [f64], ExportError> {
    match demo.obs.get(key) {
        Some(Column::LowDim { width: w, values }) if *w == width => Ok(values),
        Some(Column::LowDim { width: w, .. }) => Err(ExportError::Invalid(format!(
            "{}: obs/{key} has {w} columns, not {width}",
            demo.name
        ))),
        _ => Err(ExportError::Invalid(format!(
            "{}: obs/{key} is missing (a ds4d low-dim observation)",
            demo.name
        ))),
    }
}

fn indexed_names(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{prefix}_{i}")).collect()
}

/// The features of a file, from its first demo (every demo must have the same); cameras as
/// video at `video_fps` when given.
fn features_of(
    demo: &StoredDemo,
    images: &BTreeMap<String, Column>,
    video_fps: Option<u32>,
) -> Result<Vec<Feature>, ExportError> {
    let mut features = vec![Feature::vector(
        "observation.state",
        Kind::F32,
        [
            "eef_pos_x",
            "eef_pos_y",
            "eef_pos_z",
            "eef_quat_x",
            "eef_quat_y",
            "eef_quat_z",
            "eef_quat_w",
            "gripper_qpos_left",
            "gripper_qpos_right",
        ]
        .map(String::from)
        .to_vec(),
    )];
    if let Some(Column::LowDim { width, .. }) = demo.obs.get("object") {
        features.push(Feature::vector(
            "observation.environment_state",
            Kind::F32,
            indexed_names("object", *width),
        ));
    }
    for (obs_key, column) in images {
        if let (
            Some(key),
            Column::Image {
                height,
                width,
                channels,
                ..
            },
        ) = (image_feature_key(obs_key), column)
        {
            if *channels != 3 {
                return Err(ExportError::Invalid(format!(
                    "obs/{obs_key} has {channels} channels; LeRobot images are RGB"
                )));
            }
            features.push(Feature {
                key,
                kind: Kind::Image {
                    height: *height,
                    width: *width,
                    channels: *channels,
                },
                width: height * width * channels,
                names: ["height", "width", "channels"].map(String::from).to_vec(),
                scalar: false,
                video: video_fps.map(|fps| VideoInfo { fps }),
            });
        }
    }
    let state_width = demo.states.first().map_or(0, Vec::len);
    features.push(Feature::vector(
        "observation.sim_state",
        Kind::F64,
        indexed_names("state", state_width),
    ));
    features.push(Feature::vector(
        "action",
        Kind::F32,
        ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
            .map(String::from)
            .to_vec(),
    ));
    features.push(Feature::scalar("next.reward", Kind::F32, "reward"));
    features.push(Feature::scalar("next.done", Kind::Bool, "done"));
    features.push(Feature::scalar("next.success", Kind::Bool, "success"));
    features.push(Feature::scalar("timestamp", Kind::F32, "timestamp"));
    for key in ["frame_index", "episode_index", "index", "task_index"] {
        features.push(Feature::scalar(key, Kind::I64, key));
    }
    Ok(features)
}

/// One episode's values in `features` order.
fn episode_values(
    features: &[Feature],
    demo: &StoredDemo,
    mut images: BTreeMap<String, Column>,
    dones: &[bool],
    episode_index: usize,
    first_index: usize,
    task_index: usize,
    fps: u32,
) -> Result<Vec<Values>, ExportError> {
    let n = demo.actions.len();
    let mut out = Vec::with_capacity(features.len());
    for feature in features {
        let numbers: Vec<f64> = match feature.key.as_str() {
            "observation.state" => {
                let (pos, quat, fingers) = (
                    low_dim(demo, "robot0_eef_pos", 3)?,
                    low_dim(demo, "robot0_eef_quat", 4)?,
                    low_dim(demo, "robot0_gripper_qpos", 2)?,
                );
                (0..n)
                    .flat_map(|k| {
                        pos[3 * k..3 * k + 3]
                            .iter()
                            .chain(&quat[4 * k..4 * k + 4])
                            .chain(&fingers[2 * k..2 * k + 2])
                            .copied()
                    })
                    .collect()
            }
            "observation.environment_state" => low_dim(demo, "object", feature.width)?.to_vec(),
            "observation.sim_state" => {
                if demo.states.iter().any(|s| s.len() != feature.width) {
                    return Err(ExportError::Invalid(format!(
                        "{}: states are not {} wide like the first demo's",
                        demo.name, feature.width
                    )));
                }
                demo.states.concat()
            }
            "action" => demo.actions.iter().flatten().copied().collect(),
            "next.reward" => demo.rewards.clone(),
            "next.done" => dones.iter().map(|d| f64::from(u8::from(*d))).collect(),
            "next.success" => demo
                .rewards
                .iter()
                .map(|r| f64::from(u8::from(*r >= 1.0)))
                .collect(),
            // integers, so no rounding accumulates (LeRobot issues 3177, 3580)
            "timestamp" => (0..n).map(|k| k as f64 / f64::from(fps)).collect(),
            "frame_index" => (0..n).map(|k| k as f64).collect(),
            "episode_index" => vec![episode_index as f64; n],
            "index" => (first_index..first_index + n).map(|k| k as f64).collect(),
            "task_index" => vec![task_index as f64; n],
            key => {
                let obs_key = images
                    .keys()
                    .find(|k| image_feature_key(k).as_deref() == Some(key))
                    .cloned();
                let Some(Column::Image { pixels, .. }) = obs_key.and_then(|k| images.remove(&k))
                else {
                    return Err(ExportError::Invalid(format!(
                        "{}: no image for {key} (every demo must have the first demo's cameras)",
                        demo.name
                    )));
                };
                if pixels.len() != n * feature.width {
                    return Err(ExportError::Invalid(format!(
                        "{}: {key} has {} bytes for {n} frames of {}",
                        demo.name,
                        pixels.len(),
                        feature.width
                    )));
                }
                out.push(Values::Pixels(pixels));
                continue;
            }
        };
        if numbers.len() != n * feature.width {
            return Err(ExportError::Invalid(format!(
                "{}: {} has {} values for {n} frames of {}",
                demo.name,
                feature.key,
                numbers.len(),
                feature.width
            )));
        }
        if let Some(bad) = numbers.iter().find(|v| !v.is_finite()) {
            return Err(ExportError::Invalid(format!(
                "{}: {} holds {bad}",
                demo.name, feature.key
            )));
        }
        out.push(Values::Numbers(numbers));
    }
    Ok(out)
}

fn png_bytes(pixels: &[u8], width: usize, height: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(pixels.len() / 2);
    {
        let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Fast);
        let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(pixels).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn element_array(kind: Kind, values: &[f64]) -> ArrayRef {
    match kind {
        Kind::F32 => Arc::new(Float32Array::from_iter_values(
            values.iter().map(|v| *v as f32),
        )),
        Kind::F64 => Arc::new(Float64Array::from_iter_values(values.iter().copied())),
        Kind::Bool => Arc::new(BooleanArray::from(
            values.iter().map(|v| *v != 0.0).collect::<Vec<_>>(),
        )),
        Kind::I64 => Arc::new(Int64Array::from_iter_values(
            values.iter().map(|v| *v as i64),
        )),
        Kind::Image { .. } => unreachable!("images are not numbers"),
    }
}

fn column_array(feature: &Feature, values: &Values, frames: usize) -> Result<ArrayRef, String> {
    match (values, feature.kind) {
        (
            Values::Pixels(pixels),
            Kind::Image {
                height,
                width,
                channels,
            },
        ) => {
            let bytes = height * width * channels;
            let encoded = (0..frames)
                .map(|k| png_bytes(&pixels[k * bytes..(k + 1) * bytes], width, height))
                .collect::<Result<Vec<_>, _>>()?;
            let images: ArrayRef = Arc::new(BinaryArray::from_iter_values(encoded.iter()));
            let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; frames]));
            Ok(Arc::new(
                StructArray::try_new(image_fields(), vec![images, paths], None)
                    .map_err(|e| e.to_string())?,
            ))
        }
        (Values::Numbers(numbers), kind) => {
            let elements = element_array(kind, numbers);
            if feature.scalar {
                return Ok(elements);
            }
            let DataType::FixedSizeList(field, size) = feature.arrow_type() else {
                return Err(format!("{}: not a list feature", feature.key));
            };
            Ok(Arc::new(
                FixedSizeListArray::try_new(field, size, elements, None)
                    .map_err(|e| e.to_string())?,
            ))
        }
        _ => Err(format!("{}: values of the wrong kind", feature.key)),
    }
}

/// The data files' schema: every feature but the videos.
fn data_schema(features: &[Feature]) -> SchemaRef {
    let fields: Vec<Field> = features
        .iter()
        .filter(|f| f.video.is_none())
        .map(|f| Field::new(&f.key, f.arrow_type(), true))
        .collect();
    let hf: serde_json::Map<String, serde_json::Value> = features
        .iter()
        .filter(|f| f.video.is_none())
        .map(|f| (f.key.clone(), f.hf_json()))
        .collect();
    let metadata = std::collections::HashMap::from([(
        "huggingface".to_string(),
        serde_json::json!({"info": {"features": hf}}).to_string(),
    )]);
    Arc::new(Schema::new_with_metadata(fields, metadata))
}

fn writer_properties() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build()
}

fn create_file(path: &Path) -> Result<std::fs::File, ExportError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| io_error(parent, e))?;
    }
    std::fs::File::create(path).map_err(|e| io_error(path, e))
}

/// Writes one record batch as a whole parquet file, fsynced.
fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<(), ExportError> {
    let file = create_file(path)?;
    let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(writer_properties()))
        .map_err(|e| parquet_error(path, e))?;
    writer.write(batch).map_err(|e| parquet_error(path, e))?;
    let file = writer.into_inner().map_err(|e| parquet_error(path, e))?;
    file.sync_all().map_err(|e| io_error(path, e))
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), ExportError> {
    use std::io::Write;
    let mut file = create_file(path)?;
    let text = serde_json::to_string_pretty(value).map_err(|e| io_error(path, e))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(|e| io_error(path, e))
}

/// The (chunk, file) index of the `file_number`-th file of a kind.
fn chunk_and_file(file_number: usize) -> (usize, usize) {
    (file_number / CHUNKS_SIZE, file_number % CHUNKS_SIZE)
}

/// `dir/chunk-CCC/file-FFF.<extension>` of the `file_number`-th file.
fn chunked_path(dir: &str, file_number: usize, extension: &str) -> String {
    let (chunk, file) = chunk_and_file(file_number);
    format!("{dir}/chunk-{chunk:03}/file-{file:03}.{extension}")
}

fn chunk_file(kind: &str, file_number: usize) -> String {
    chunked_path(kind, file_number, "parquet")
}

/// The data files, one after another: a new one past `DATA_FILE_SIZE_IN_MB`.
struct DataFiles {
    root: PathBuf,
    schema: SchemaRef,
    current: Option<(PathBuf, ArrowWriter<std::fs::File>)>,
    file_number: usize,
    files: usize,
}

impl DataFiles {
    /// Appends an episode; returns its (chunk, file) index.
    fn write(&mut self, batch: &RecordBatch) -> Result<(usize, usize), ExportError> {
        if self.current.is_none() {
            let path = self.root.join(chunk_file("data", self.file_number));
            let file = create_file(&path)?;
            let writer = ArrowWriter::try_new(file, self.schema.clone(), Some(writer_properties()))
                .map_err(|e| parquet_error(&path, e))?;
            self.current = Some((path, writer));
            self.files += 1;
        }
        let Some((path, writer)) = self.current.as_mut() else {
            return Err(ExportError::Invalid("no data file open".into()));
        };
        writer.write(batch).map_err(|e| parquet_error(path, e))?;
        // one row group an episode
        writer.flush().map_err(|e| parquet_error(path, e))?;
        let at = chunk_and_file(self.file_number);
        if writer.bytes_written() >= DATA_FILE_SIZE_IN_MB << 20 {
            self.close()?;
            self.file_number += 1;
        }
        Ok(at)
    }

    fn close(&mut self) -> Result<(), ExportError> {
        if let Some((path, writer)) = self.current.take() {
            let file = writer.into_inner().map_err(|e| parquet_error(&path, e))?;
            file.sync_all().map_err(|e| io_error(&path, e))?;
        }
        Ok(())
    }
}

const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// ds4d's own file in `meta/`: every image feature's per-channel value counts, so that an
/// append recomputes exact statistics without decoding the videos (LeRobot ignores it).
const HISTOGRAMS_FILE: &str = "meta/ds4d_image_histograms.json";

fn video_file(key: &str, file_number: usize) -> String {
    chunked_path(&format!("videos/{key}"), file_number, "mp4")
}

/// Where an episode's frames of one camera are: the file and the time span in it.
#[derive(Clone, Copy, Debug)]
struct VideoAt {
    chunk: usize,
    file: usize,
    from_timestamp: f64,
    to_timestamp: f64,
}

/// One camera's MP4 files, one after another: a new one past `VIDEO_FILE_SIZE_IN_MB`.
struct VideoFiles {
    root: PathBuf,
    key: String,
    width: usize,
    height: usize,
    fps: u32,
    settings: H264Settings,
    current: Option<Mp4Writer>,
    file_number: usize,
    files: usize,
}

impl VideoFiles {
    /// Appends an episode's frames (`frames` of them in `pixels`).
    fn write(&mut self, pixels: &[u8], frames: usize) -> Result<VideoAt, ExportError> {
        if self
            .current
            .as_ref()
            .is_some_and(|w| w.bytes_on_disk() >= (VIDEO_FILE_SIZE_IN_MB << 20) as u64)
        {
            self.close()?;
            self.file_number += 1;
        }
        let writer = match &mut self.current {
            Some(writer) => writer,
            None => {
                let path = self.root.join(video_file(&self.key, self.file_number));
                self.files += 1;
                self.current.insert(Mp4Writer::create(
                    &path,
                    self.width,
                    self.height,
                    self.fps,
                    &self.settings,
                )?)
            }
        };
        let first = writer.frames();
        writer.write_frames(pixels)?;
        // from integer frame counts, so no error accumulates over the episodes of a file
        let fps = f64::from(self.fps);
        let (chunk, file) = chunk_and_file(self.file_number);
        Ok(VideoAt {
            chunk,
            file,
            from_timestamp: first as f64 / fps,
            to_timestamp: (first + frames) as f64 / fps,
        })
    }

    fn close(&mut self) -> Result<(), ExportError> {
        if let Some(writer) = self.current.take() {
            writer.finish()?;
        }
        Ok(())
    }
}

/// One exported episode's row of `meta/episodes`.
struct EpisodeRow {
    length: usize,
    data_at: (usize, usize),
    from_index: usize,
    /// In the order of the video features.
    videos: Vec<VideoAt>,
    stats: Vec<Stats>,
}

/// A list column of per-episode values (`list<T>`), `rows[e]` the values of episode e.
fn list_column(kind: Kind, rows: &[Vec<f64>]) -> ArrayRef {
    let values: Vec<f64> = rows.iter().flatten().copied().collect();
    let element = match kind {
        Kind::Image { .. } => Kind::F64,
        other => other,
    };
    let field = Arc::new(Field::new(
        "element",
        element_array(element, &[]).data_type().clone(),
        true,
    ));
    Arc::new(ListArray::new(
        field,
        OffsetBuffer::from_lengths(rows.iter().map(Vec::len)),
        element_array(element, &values),
        None,
    ))
}

/// An image statistic per episode: `list<list<list<double>>>` of shape (C, 1, 1).
fn nested_image_column(rows: &[Vec<f64>]) -> ArrayRef {
    let values: Vec<f64> = rows.iter().flatten().copied().collect();
    let n = values.len();
    let inner_field = Arc::new(Field::new("element", DataType::Float64, true));
    let inner: ArrayRef = Arc::new(ListArray::new(
        inner_field.clone(),
        OffsetBuffer::from_lengths(std::iter::repeat_n(1, n)),
        Arc::new(Float64Array::from(values)),
        None,
    ));
    let middle_field = Arc::new(Field::new("element", inner.data_type().clone(), true));
    let middle: ArrayRef = Arc::new(ListArray::new(
        middle_field.clone(),
        OffsetBuffer::from_lengths(std::iter::repeat_n(1, n)),
        inner,
        None,
    ));
    let outer_field = Arc::new(Field::new("element", middle.data_type().clone(), true));
    Arc::new(ListArray::new(
        outer_field,
        OffsetBuffer::from_lengths(rows.iter().map(Vec::len)),
        middle,
        None,
    ))
}

fn episodes_batch(
    features: &[Feature],
    rows: &[EpisodeRow],
    first_episode: usize,
    task: &str,
) -> Result<RecordBatch, String> {
    let ints = |f: &dyn Fn(usize, &EpisodeRow) -> usize| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            rows.iter()
                .enumerate()
                .map(|(e, r)| f(first_episode + e, r) as i64),
        ))
    };
    let mut columns: Vec<(String, ArrayRef)> = vec![
        ("episode_index".into(), ints(&|e, _| e)),
        (
            "tasks".into(),
            Arc::new(ListArray::new(
                Arc::new(Field::new("element", DataType::Utf8, true)),
                OffsetBuffer::from_lengths(std::iter::repeat_n(1, rows.len())),
                Arc::new(StringArray::from(vec![task; rows.len()])),
                None,
            )),
        ),
        ("length".into(), ints(&|_, r| r.length)),
        ("data/chunk_index".into(), ints(&|_, r| r.data_at.0)),
        ("data/file_index".into(), ints(&|_, r| r.data_at.1)),
        ("dataset_from_index".into(), ints(&|_, r| r.from_index)),
        (
            "dataset_to_index".into(),
            ints(&|_, r| r.from_index + r.length),
        ),
    ];
    for (v, feature) in features.iter().filter(|f| f.video.is_some()).enumerate() {
        let key = &feature.key;
        let at = |r: &EpisodeRow| r.videos[v];
        columns.push((
            format!("videos/{key}/chunk_index"),
            ints(&|_, r| at(r).chunk),
        ));
        columns.push((format!("videos/{key}/file_index"), ints(&|_, r| at(r).file)));
        for (name, pick) in [
            (
                "from_timestamp",
                (|a: VideoAt| a.from_timestamp) as fn(VideoAt) -> f64,
            ),
            ("to_timestamp", |a: VideoAt| a.to_timestamp),
        ] {
            columns.push((
                format!("videos/{key}/{name}"),
                Arc::new(Float64Array::from_iter_values(
                    rows.iter().map(|r| pick(at(r))),
                )),
            ));
        }
    }
    for (k, feature) in features.iter().enumerate() {
        let per_episode = |pick: &dyn Fn(&Stats) -> Vec<f64>| -> Vec<Vec<f64>> {
            rows.iter().map(|r| pick(&r.stats[k])).collect()
        };
        let column = |values: Vec<Vec<f64>>, kind: Kind| match feature.kind {
            Kind::Image { .. } => nested_image_column(&values),
            _ => list_column(kind, &values),
        };
        let extreme_kind = match feature.kind {
            Kind::Bool | Kind::I64 => feature.kind,
            _ => Kind::F64,
        };
        let name = |stat: &str| format!("stats/{}/{stat}", feature.key);
        columns.push((
            name("min"),
            column(per_episode(&|s| s.min.clone()), extreme_kind),
        ));
        columns.push((
            name("max"),
            column(per_episode(&|s| s.max.clone()), extreme_kind),
        ));
        columns.push((
            name("mean"),
            column(per_episode(&|s| s.mean.clone()), Kind::F64),
        ));
        columns.push((
            name("std"),
            column(per_episode(&|s| s.std.clone()), Kind::F64),
        ));
        columns.push((
            name("count"),
            list_column(Kind::I64, &per_episode(&|s| vec![s.count as f64])),
        ));
        for (q, (_, qname)) in QUANTILES.iter().enumerate() {
            columns.push((
                name(qname),
                column(per_episode(&|s| s.quantiles[q].clone()), Kind::F64),
            ));
        }
    }
    columns.push(("meta/episodes/chunk_index".into(), ints(&|_, _| 0)));
    columns.push(("meta/episodes/file_index".into(), ints(&|_, _| 0)));
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, array)| Field::new(name, array.data_type().clone(), true))
        .collect();
    RecordBatch::try_new(
        Arc::new(Schema::new(fields)),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .map_err(|e| e.to_string())
}

/// `meta/tasks.parquet` as pandas writes a frame indexed by the task string.
fn tasks_batch(tasks: &[String]) -> Result<RecordBatch, String> {
    let pandas = serde_json::json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "ds4d", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    let schema = Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("__index_level_0__", DataType::LargeUtf8, true),
        ],
        std::collections::HashMap::from([("pandas".to_string(), pandas.to_string())]),
    );
    RecordBatch::try_new(
        Arc::new(schema),
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(LargeStringArray::from_iter_values(tasks.iter())),
        ],
    )
    .map_err(|e| e.to_string())
}

/// Statistics of one feature's values (an episode's or, concatenated, the dataset's).
fn feature_stats(feature: &Feature, values: &Values, frames: usize) -> Stats {
    match (values, feature.kind) {
        (Values::Pixels(pixels), Kind::Image { channels, .. }) => {
            let mut h = vec![[0u64; 256]; channels];
            histogram(pixels, channels, &mut h);
            histogram_stats(&h, frames)
        }
        (Values::Numbers(numbers), _) => number_stats(numbers, feature.width),
        _ => number_stats(&[], 1),
    }
}

/// A dataset ds4d exported before, read for `append`.
struct Existing {
    fps: u32,
    episodes: usize,
    frames: usize,
    data_files: usize,
    tasks: Vec<String>,
    features: serde_json::Value,
    episode_batches: Vec<RecordBatch>,
    /// Per image feature, its per-channel value counts (`HISTOGRAMS_FILE`), where ds4d wrote them.
    histograms: BTreeMap<String, Vec<[u64; 256]>>,
    /// MP4 files per video feature.
    video_files: BTreeMap<String, usize>,
}

fn read_histograms(path: &Path) -> Result<BTreeMap<String, Vec<[u64; 256]>>, ExportError> {
    if !path.exists() {
        return Ok(BTreeMap::new());
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    let parsed: BTreeMap<String, Vec<Vec<u64>>> =
        serde_json::from_str(&text).map_err(|e| io_error(path, e))?;
    parsed
        .into_iter()
        .map(|(key, channels)| {
            let channels = channels
                .into_iter()
                .map(|counts| <[u64; 256]>::try_from(counts.as_slice()))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|_| io_error(path, format!("{key}: not 256 counts a channel")))?;
            Ok((key, channels))
        })
        .collect()
}

fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, ExportError> {
    let file = std::fs::File::open(path).map_err(|e| io_error(path, e))?;
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| parquet_error(path, e))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| parquet_error(path, e))
}

fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, ExportError> {
    chunked_files(dir, "parquet")
}

/// The files `dir/chunk-*/file-*.<extension>`, in order.
fn chunked_files(dir: &Path, extension: &str) -> Result<Vec<PathBuf>, ExportError> {
    let mut files = Vec::new();
    for chunk in std::fs::read_dir(dir).map_err(|e| io_error(dir, e))? {
        let chunk = chunk.map_err(|e| io_error(dir, e))?.path();
        if chunk.is_dir() {
            for file in std::fs::read_dir(&chunk).map_err(|e| io_error(&chunk, e))? {
                let file = file.map_err(|e| io_error(&chunk, e))?.path();
                if file.extension().is_some_and(|x| x == extension) {
                    files.push(file);
                }
            }
        }
    }
    files.sort();
    Ok(files)
}

fn copy_tree(from: &Path, to: &Path) -> Result<(), ExportError> {
    std::fs::create_dir_all(to).map_err(|e| io_error(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io_error(from, e))? {
        let entry = entry.map_err(|e| io_error(from, e))?;
        let target = to.join(entry.file_name());
        if entry.file_type().map_err(|e| io_error(from, e))?.is_dir() {
            copy_tree(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target).map_err(|e| io_error(&target, e))?;
        }
    }
    Ok(())
}

impl Existing {
    fn read(root: &Path) -> Result<Self, ExportError> {
        let info_path = root.join("meta/info.json");
        let info: serde_json::Value = std::fs::read_to_string(&info_path)
            .map_err(|e| io_error(&info_path, e))
            .and_then(|text| serde_json::from_str(&text).map_err(|e| io_error(&info_path, e)))?;
        if info["codebase_version"] != CODEBASE_VERSION {
            return Err(ExportError::Invalid(format!(
                "{} is not a LeRobot {CODEBASE_VERSION} dataset (what ds4d appends to)",
                root.display()
            )));
        }
        let number = |key: &str| info[key].as_u64().map(|v| v as usize);
        let (Some(episodes), Some(frames), Some(fps)) = (
            number("total_episodes"),
            number("total_frames"),
            number("fps"),
        ) else {
            return Err(ExportError::Invalid(format!(
                "{}: no totals or fps",
                info_path.display()
            )));
        };
        let mut tasks = Vec::new();
        for batch in read_parquet(&root.join("meta/tasks.parquet"))? {
            let column = batch
                .column_by_name("__index_level_0__")
                .and_then(|c| c.as_any().downcast_ref::<LargeStringArray>())
                .ok_or_else(|| {
                    ExportError::Invalid("meta/tasks.parquet has no task strings".into())
                })?;
            tasks.extend(column.iter().map(|t| t.unwrap_or_default().to_string()));
        }
        let episode_batches = read_parquet(&root.join(chunk_file("meta/episodes", 0)))?;
        let rows: usize = episode_batches.iter().map(RecordBatch::num_rows).sum();
        if rows != episodes {
            return Err(ExportError::Invalid(format!(
                "meta/episodes has {rows} rows, info.json says {episodes} episodes"
            )));
        }
        let mut video_files = BTreeMap::new();
        for (key, feature) in info["features"].as_object().into_iter().flatten() {
            if feature["dtype"] == "video" {
                let dir = root.join("videos").join(key);
                video_files.insert(key.clone(), chunked_files(&dir, "mp4")?.len());
            }
        }
        Ok(Self {
            fps: fps as u32,
            episodes,
            frames,
            data_files: parquet_files(&root.join("data"))?.len(),
            tasks,
            features: info["features"].clone(),
            episode_batches,
            histograms: read_histograms(&root.join(HISTOGRAMS_FILE))?,
            video_files,
        })
    }

    fn check_features(&self, features: &[Feature]) -> Result<(), ExportError> {
        let ours: serde_json::Map<String, serde_json::Value> = features
            .iter()
            .map(|f| (f.key.clone(), f.info_json()))
            .collect();
        if serde_json::Value::Object(ours.clone()) != self.features {
            let theirs: Vec<&String> = self
                .features
                .as_object()
                .map(|m| m.keys().collect())
                .unwrap_or_default();
            return Err(ExportError::Invalid(format!(
                "the file's features ({:?}) are not the dataset's ({theirs:?}): other cameras, \
                 image size, video setting or task",
                ours.keys().collect::<Vec<_>>()
            )));
        }
        Ok(())
    }

    /// Adds every frame already in the dataset's data files to the statistics' inputs.
    fn add_values(
        &self,
        root: &Path,
        features: &[Feature],
        numbers: &mut [Vec<f64>],
        histograms: &mut [Vec<[u64; 256]>],
    ) -> Result<(), ExportError> {
        use arrow_array::Array;
        use arrow_array::cast::AsArray;
        use arrow_array::types::{Float32Type, Float64Type, Int64Type};
        fn push_numbers(array: &dyn Array, into: &mut Vec<f64>) -> Result<(), String> {
            match array.data_type() {
                DataType::Float32 => into.extend(
                    array
                        .as_primitive::<Float32Type>()
                        .values()
                        .iter()
                        .map(|v| f64::from(*v)),
                ),
                DataType::Float64 => {
                    into.extend(array.as_primitive::<Float64Type>().values().iter().copied())
                }
                DataType::Int64 => into.extend(
                    array
                        .as_primitive::<Int64Type>()
                        .values()
                        .iter()
                        .map(|v| *v as f64),
                ),
                DataType::Boolean => into.extend(
                    array
                        .as_boolean()
                        .iter()
                        .map(|v| f64::from(u8::from(v == Some(true)))),
                ),
                DataType::FixedSizeList(..) => {
                    push_numbers(array.as_fixed_size_list().values().as_ref(), into)?
                }
                other => return Err(format!("unexpected column type {other}")),
            }
            Ok(())
        }
        // images: the counts ds4d kept, or else (PNG only) the pixels themselves
        let mut counted = vec![false; features.len()];
        for (k, feature) in features.iter().enumerate() {
            if let Some(kept) = self.histograms.get(&feature.key) {
                if kept.len() != histograms[k].len() {
                    return Err(ExportError::Invalid(format!(
                        "{HISTOGRAMS_FILE}: {} has {} channels",
                        feature.key,
                        kept.len()
                    )));
                }
                for (into, from) in histograms[k].iter_mut().zip(kept) {
                    for (a, b) in into.iter_mut().zip(from) {
                        *a += b;
                    }
                }
                counted[k] = true;
            } else if feature.video.is_some() {
                return Err(ExportError::Invalid(format!(
                    "{}: no pixel counts for {} in {HISTOGRAMS_FILE} (not exported by this \
                     ds4d); export the files together instead",
                    root.display(),
                    feature.key
                )));
            }
        }
        for path in parquet_files(&root.join("data"))? {
            for batch in read_parquet(&path)? {
                for (k, feature) in features.iter().enumerate() {
                    if counted[k] {
                        continue;
                    }
                    let column = batch.column_by_name(&feature.key).ok_or_else(|| {
                        ExportError::Invalid(format!(
                            "{}: no column {}",
                            path.display(),
                            feature.key
                        ))
                    })?;
                    match feature.kind {
                        Kind::Image { channels, .. } => {
                            let bytes = column.as_struct().column(0).as_binary::<i32>();
                            for png in bytes.iter().flatten() {
                                let pixels = decode_png(png).map_err(|e| {
                                    ExportError::Invalid(format!(
                                        "{}: {}: {e}",
                                        path.display(),
                                        feature.key
                                    ))
                                })?;
                                histogram(&pixels, channels, &mut histograms[k]);
                            }
                        }
                        _ => push_numbers(column.as_ref(), &mut numbers[k]).map_err(|e| {
                            ExportError::Invalid(format!(
                                "{}: {}: {e}",
                                path.display(),
                                feature.key
                            ))
                        })?,
                    }
                }
            }
        }
        Ok(())
    }
}

fn decode_png(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
    let mut pixels = vec![0; reader.output_buffer_size().ok_or("image too large")?];
    let info = reader.next_frame(&mut pixels).map_err(|e| e.to_string())?;
    pixels.truncate(info.buffer_size());
    Ok(pixels)
}

/// Exports `src` (a ds4d robomimic HDF5 file) as a LeRobot v3.0 dataset at `out`;
/// `progress(done, total)` after each episode.
pub fn export(
    src: &Path,
    out: &Path,
    options: &ExportOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<ExportReport, ExportError> {
    let started = Instant::now();
    if options.fps == 0 {
        return Err(ExportError::Invalid("fps must be at least 1".into()));
    }
    if options.overwrite && options.append {
        return Err(ExportError::Invalid(
            "--overwrite and --append exclude each other".into(),
        ));
    }
    let appending = options.append && out.exists();
    if out.exists() && !options.overwrite && !options.append {
        return Err(ExportError::Exists(out.to_path_buf()));
    }
    let names = dataset::demo_names(src)?;
    if names.is_empty() {
        return Err(ExportError::Invalid(format!(
            "{} has no demonstrations",
            src.display()
        )));
    }
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| io_error(parent, e))?;
    let leaf = out
        .file_name()
        .ok_or_else(|| ExportError::Invalid(format!("{} names no folder", out.display())))?
        .to_string_lossy()
        .to_string();
    let staging = parent.join(format!(".{leaf}.partial-{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| io_error(&staging, e))?;
    }
    let result = (|| {
        let existing = if appending {
            let existing = Existing::read(out)?;
            copy_tree(out, &staging)?;
            Some(existing)
        } else {
            None
        };
        write_all(src, &staging, &names, options, existing, &mut progress)
    })();
    let report = match result {
        Ok(report) => report,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    // into place: the old dataset (with --overwrite) aside first, removed after
    let old = parent.join(format!(".{leaf}.old-{}", std::process::id()));
    if out.exists() {
        std::fs::rename(out, &old).map_err(|e| io_error(out, e))?;
    }
    std::fs::rename(&staging, out).map_err(|e| io_error(out, e))?;
    if let Ok(dir) = std::fs::File::open(parent) {
        let _ = dir.sync_all();
    }
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io_error(&old, e))?;
    }
    let bytes = folder_bytes(out);
    let wall_s = started.elapsed().as_secs_f64();
    Ok(ExportReport {
        out: out.to_path_buf(),
        bytes,
        wall_s,
        frames_per_s: report.frames as f64 / wall_s.max(1e-9),
        ..report
    })
}

fn folder_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|entry| match entry.file_type() {
            Ok(t) if t.is_dir() => folder_bytes(&entry.path()),
            _ => entry.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

fn write_all(
    src: &Path,
    root: &Path,
    names: &[String],
    options: &ExportOptions,
    existing: Option<Existing>,
    progress: &mut impl FnMut(usize, usize),
) -> Result<ExportReport, ExportError> {
    let mut features: Option<Vec<Feature>> = None;
    let mut data: Option<DataFiles> = None;
    let mut videos: Vec<VideoFiles> = Vec::new();
    let mut rows: Vec<EpisodeRow> = Vec::with_capacity(names.len());
    // every frame's numbers per feature, and the image histograms, for meta/stats.json
    let mut all_numbers: Vec<Vec<f64>> = Vec::new();
    let mut all_histograms: Vec<Vec<[u64; 256]>> = Vec::new();
    let (first_episode, first_frame, first_file) = existing
        .as_ref()
        .map_or((0, 0, 0), |e| (e.episodes, e.frames, e.data_files));
    let mut tasks = existing.as_ref().map_or_else(Vec::new, |e| e.tasks.clone());
    let task_index = match tasks.iter().position(|t| *t == options.task_description) {
        Some(k) => k,
        None => {
            tasks.push(options.task_description.clone());
            tasks.len() - 1
        }
    };
    if let Some(existing) = &existing
        && existing.fps != options.fps
    {
        return Err(ExportError::Invalid(format!(
            "the dataset is at {} fps, this export at {}",
            existing.fps, options.fps
        )));
    }
    let mut frames = first_frame;
    for (k, name) in names.iter().enumerate() {
        let episode_index = first_episode + k;
        let demo = dataset::read_demo(src, name)?;
        let (images, dones) = dataset::read_demo_images_and_dones(src, name)?;
        let n = demo.actions.len();
        if n == 0 {
            return Err(ExportError::Invalid(format!("{name} has no steps")));
        }
        let features = match &features {
            Some(f) => f,
            None => {
                let video_fps = options.video.as_ref().map(|_| options.fps);
                let f = features_of(&demo, &images, video_fps)?;
                if let Some(existing) = &existing {
                    existing.check_features(&f)?;
                }
                if let Some(settings) = &options.video
                    && f.iter().any(|f| f.video.is_some())
                {
                    video::check_encoder()?;
                    for feature in f.iter().filter(|f| f.video.is_some()) {
                        let Kind::Image { height, width, .. } = feature.kind else {
                            continue;
                        };
                        let first_file = existing
                            .as_ref()
                            .and_then(|e| e.video_files.get(&feature.key).copied())
                            .unwrap_or(0);
                        videos.push(VideoFiles {
                            root: root.to_path_buf(),
                            key: feature.key.clone(),
                            width,
                            height,
                            fps: options.fps,
                            settings: settings.clone(),
                            current: None,
                            file_number: first_file,
                            files: first_file,
                        });
                    }
                }
                all_numbers = vec![Vec::new(); f.len()];
                all_histograms = f
                    .iter()
                    .map(|feature| match feature.kind {
                        Kind::Image { channels, .. } => vec![[0u64; 256]; channels],
                        _ => Vec::new(),
                    })
                    .collect();
                if let Some(existing) = &existing {
                    existing.add_values(root, &f, &mut all_numbers, &mut all_histograms)?;
                }
                data = Some(DataFiles {
                    root: root.to_path_buf(),
                    schema: data_schema(&f),
                    current: None,
                    file_number: first_file,
                    files: first_file,
                });
                features.insert(f)
            }
        };
        let values = episode_values(
            features,
            &demo,
            images,
            &dones,
            episode_index,
            frames,
            task_index,
            options.fps,
        )?;
        let mut video_at = Vec::with_capacity(videos.len());
        let mut camera = videos.iter_mut();
        for (feature, v) in features.iter().zip(&values) {
            if let (Some(_), Values::Pixels(pixels)) = (&feature.video, v) {
                let Some(files) = camera.next() else {
                    return Err(ExportError::Invalid("a camera without video files".into()));
                };
                video_at.push(files.write(pixels, n)?);
            }
        }
        let columns = features
            .iter()
            .zip(&values)
            .filter(|(f, _)| f.video.is_none())
            .map(|(f, v)| column_array(f, v, n))
            .collect::<Result<Vec<_>, _>>()
            .map_err(ExportError::Invalid)?;
        let Some(files) = data.as_mut() else {
            return Err(ExportError::Invalid("no data files".into()));
        };
        let batch = RecordBatch::try_new(files.schema.clone(), columns)
            .map_err(|e| ExportError::Invalid(format!("{name}: {e}")))?;
        let data_at = files.write(&batch)?;
        let stats = features
            .iter()
            .zip(&values)
            .map(|(f, v)| feature_stats(f, v, n))
            .collect();
        for (k, (feature, v)) in features.iter().zip(&values).enumerate() {
            match (v, feature.kind) {
                (Values::Pixels(pixels), Kind::Image { channels, .. }) => {
                    histogram(pixels, channels, &mut all_histograms[k])
                }
                (Values::Numbers(numbers), _) => all_numbers[k].extend_from_slice(numbers),
                _ => {}
            }
        }
        rows.push(EpisodeRow {
            length: n,
            data_at,
            from_index: frames,
            videos: video_at,
            stats,
        });
        frames += n;
        progress(k + 1, names.len());
    }
    let (Some(features), Some(mut files)) = (features, data) else {
        return Err(ExportError::Invalid("nothing to export".into()));
    };
    files.close()?;
    for camera in &mut videos {
        camera.close()?;
    }
    let task = options.task_description.as_str();
    let mut episodes =
        episodes_batch(&features, &rows, first_episode, task).map_err(ExportError::Invalid)?;
    if let Some(existing) = &existing {
        let mut batches = existing.episode_batches.clone();
        batches.push(episodes);
        episodes =
            arrow_select::concat::concat_batches(&batches[0].schema(), &batches).map_err(|e| {
                ExportError::Invalid(format!(
                    "the dataset's episode table is not the one ds4d writes: {e}"
                ))
            })?;
    }
    write_parquet(&root.join(chunk_file("meta/episodes", 0)), &episodes)?;
    write_parquet(
        &root.join("meta/tasks.parquet"),
        &tasks_batch(&tasks).map_err(ExportError::Invalid)?,
    )?;
    let total_episodes = first_episode + rows.len();
    let stats: serde_json::Map<String, serde_json::Value> = features
        .iter()
        .enumerate()
        .map(|(k, feature)| {
            let stats = match feature.kind {
                Kind::Image { .. } => histogram_stats(&all_histograms[k], frames),
                _ => number_stats(&all_numbers[k], feature.width),
            };
            (feature.key.clone(), stats.to_json(feature.kind))
        })
        .collect();
    write_json(
        &root.join("meta/stats.json"),
        &serde_json::Value::Object(stats),
    )?;
    let counts: serde_json::Map<String, serde_json::Value> = features
        .iter()
        .enumerate()
        .filter(|(_, f)| matches!(f.kind, Kind::Image { .. }))
        .map(|(k, f)| {
            let channels: Vec<&[u64]> = all_histograms[k].iter().map(|h| &h[..]).collect();
            (f.key.clone(), serde_json::json!(channels))
        })
        .collect();
    if !counts.is_empty() {
        write_json(
            &root.join(HISTOGRAMS_FILE),
            &serde_json::Value::Object(counts),
        )?;
    }
    let info_features: serde_json::Map<String, serde_json::Value> = features
        .iter()
        .map(|f| (f.key.clone(), f.info_json()))
        .collect();
    let info = serde_json::json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": options.robot_type,
        "total_episodes": total_episodes,
        "total_frames": frames,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILE_SIZE_IN_MB,
        "fps": options.fps,
        "splits": {"train": format!("0:{total_episodes}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": features.iter().any(|f| f.video.is_some()).then_some(VIDEO_PATH),
        "features": info_features,
    });
    write_json(&root.join("meta/info.json"), &info)?;
    Ok(ExportReport {
        out: root.to_path_buf(),
        episodes: total_episodes,
        frames,
        data_files: files.files,
        video_files: videos.iter().map(|v| v.files).sum(),
        features: features.iter().map(|f| f.key.clone()).collect(),
        bytes: 0,
        wall_s: 0.0,
        frames_per_s: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_numpys_linear_ones() {
        let sorted: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(quantile_sorted(&sorted, 0.5), 5.0);
        assert!((quantile_sorted(&sorted, 0.01) - 0.1).abs() < 1e-12);
        assert!((quantile_sorted(&sorted, 0.99) - 9.9).abs() < 1e-12);
    }

    #[test]
    fn histogram_stats_equal_the_stats_of_the_values() {
        let pixels: Vec<u8> = (0..300u32).map(|v| (v * 37 % 256) as u8).collect();
        let mut h = vec![[0u64; 256]; 3];
        histogram(&pixels, 3, &mut h);
        let from_histogram = histogram_stats(&h, 100);
        let values: Vec<f64> = pixels.iter().map(|v| f64::from(*v) / 255.0).collect();
        let direct = number_stats(&values, 3);
        for c in 0..3 {
            assert!((from_histogram.mean[c] - direct.mean[c]).abs() < 1e-12);
            assert!((from_histogram.std[c] - direct.std[c]).abs() < 1e-12);
            assert_eq!(from_histogram.min[c], direct.min[c]);
            for q in 0..QUANTILES.len() {
                assert!(
                    (from_histogram.quantiles[q][c] - direct.quantiles[q][c]).abs() < 1e-12,
                    "channel {c} quantile {q}"
                );
            }
        }
    }

    #[test]
    fn camera_keys_become_lerobot_image_features() {
        assert_eq!(
            image_feature_key("agentview_image").as_deref(),
            Some("observation.images.agentview")
        );
        assert_eq!(
            image_feature_key("robot0_eye_in_hand_image").as_deref(),
            Some("observation.images.eye_in_hand")
        );
        assert_eq!(image_feature_key("object"), None);
    }
}
