//! robomimic HDF5 datasets: writing finished episodes durably (one open-write-flush-close cycle
//! per episode, so a crash between writes leaves a file that opens), appending with continued
//! numbering, train/valid masks, and reading a file's summary back.
//!
//! Layout (robomimic's, plus attributes of our own):
//! `/data` attrs `total`, `env_args` (JSON, variable-length UTF-8), `ds4d_format_version`;
//! `/data/demo_N` attrs `num_samples` + episode metadata, datasets `actions` (N x 7, in [-1, 1]),
//! `actions_abs`, `states`, `rewards`, `dones`, `obs/<key>`, `next_obs/<key>`, `input_stream`;
//! `/mask/<filter>` arrays of demo names (byte strings): `train`/`valid` (90/10), `20_percent`,
//! `50_percent` and their `_train`/`_valid` halves; `/rejected/attempt_N`: failed or discarded
//! episodes with their reason, kept out of `/data` so robomimic never trains on them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use hdf5::types::{FixedAscii, VarLenUnicode};

use super::episode::{Column, Episode, Rejection};

/// Written as `/data` attribute `ds4d_format_version`; bumped when the layout changes.
pub const FORMAT_VERSION: &str = "ds4d-robomimic-1";

/// Bytes a dataset's file system must have free before an episode starts or is written,
/// on top of twice the episode's estimated size.
pub const MIN_FREE_BYTES: u64 = 64 << 20;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: not enough free space: {free_bytes} bytes free, {needed_bytes} needed")]
    NoSpace {
        path: PathBuf,
        free_bytes: u64,
        needed_bytes: u64,
    },
    #[error("{path}: HDF5 error while {action}: {source}")]
    Hdf5 {
        path: PathBuf,
        action: String,
        source: hdf5::Error,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("episode is empty: nothing to write")]
    EmptyEpisode,
}

fn h5<T>(path: &Path, action: &str, result: hdf5::Result<T>) -> Result<T, DatasetError> {
    result.map_err(|source| DatasetError::Hdf5 {
        path: path.to_path_buf(),
        action: action.to_string(),
        source,
    })
}

/// Free bytes on the file system holding `dir`.
pub fn free_bytes(dir: &Path) -> Result<u64, DatasetError> {
    use std::os::unix::ffi::OsStrExt;
    let c_path =
        std::ffi::CString::new(dir.as_os_str().as_bytes()).map_err(|_| DatasetError::Io {
            path: dir.to_path_buf(),
            message: "path contains a NUL byte".into(),
        })?;
    let mut stats = std::mem::MaybeUninit::<libc::statvfs>::zeroed();
    // SAFETY: c_path is a valid NUL-terminated string and stats points to writable memory of the
    // right size; statvfs only writes into it.
    let rc = unsafe { libc::statvfs(c_path.as_ptr(), stats.as_mut_ptr()) };
    if rc != 0 {
        let error = std::io::Error::last_os_error();
        return Err(DatasetError::Io {
            path: dir.to_path_buf(),
            message: format!("cannot query free space: {error}"),
        });
    }
    // SAFETY: statvfs returned 0, so it filled the struct.
    let stats = unsafe { stats.assume_init() };
    // the field types differ between platforms (u32 on 32-bit Linux), so the casts stay
    #[allow(clippy::unnecessary_cast)]
    let free = stats.f_bavail as u64 * stats.f_frsize as u64;
    Ok(free)
}

/// Checks, before an operator starts, that `path` can be written: its folder exists and is
/// writable, an existing file is a ds4d/robomimic dataset, and `needed_bytes` (plus
/// `MIN_FREE_BYTES`) are free.
pub fn preflight(path: &Path, needed_bytes: u64) -> Result<(), DatasetError> {
    preflight_with_reserve(path, needed_bytes, MIN_FREE_BYTES)
}

/// `preflight` with an explicit free-space reserve (bytes beyond `needed_bytes`).
pub fn preflight_with_reserve(
    path: &Path,
    needed_bytes: u64,
    reserve_bytes: u64,
) -> Result<(), DatasetError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(DatasetError::Io {
            path: path.to_path_buf(),
            message: format!("folder {} does not exist", dir.display()),
        });
    }
    // a real write, not a permission guess: create and remove a probe file
    let probe = dir.join(format!(".ds4d-write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"probe").map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: format!("folder {} is not writable: {e}", dir.display()),
    })?;
    let _ = std::fs::remove_file(&probe);
    if path.exists() {
        let file = h5(
            path,
            "opening the existing dataset",
            hdf5::File::open_rw(path),
        )?;
        let data = h5(path, "reading /data", file.group("data"))?;
        read_string_attr(path, &data, "env_args")?;
    }
    let free = free_bytes(&dir)?;
    let needed = needed_bytes.saturating_add(reserve_bytes);
    if free < needed {
        return Err(DatasetError::NoSpace {
            path: path.to_path_buf(),
            free_bytes: free,
            needed_bytes: needed,
        });
    }
    Ok(())
}

fn write_string_attr(
    path: &Path,
    location: &hdf5::Location,
    name: &str,
    value: &str,
) -> Result<(), DatasetError> {
    let value = VarLenUnicode::from_str(value).map_err(|e| DatasetError::Format {
        path: path.to_path_buf(),
        message: format!("attribute {name}: {e}"),
    })?;
    if location.attr(name).is_ok() {
        h5(
            path,
            &format!("replacing attribute {name}"),
            location.delete_attr(name),
        )?;
    }
    let attr = h5(
        path,
        &format!("creating attribute {name}"),
        location.new_attr::<VarLenUnicode>().shape(()).create(name),
    )?;
    h5(
        path,
        &format!("writing attribute {name}"),
        attr.write_scalar(&value),
    )
}

fn write_scalar_attr<T: hdf5::H5Type>(
    path: &Path,
    location: &hdf5::Location,
    name: &str,
    value: T,
) -> Result<(), DatasetError> {
    if location.attr(name).is_ok() {
        h5(
            path,
            &format!("replacing attribute {name}"),
            location.delete_attr(name),
        )?;
    }
    let attr = h5(
        path,
        &format!("creating attribute {name}"),
        location.new_attr::<T>().shape(()).create(name),
    )?;
    h5(
        path,
        &format!("writing attribute {name}"),
        attr.write_scalar(&value),
    )
}

fn read_string_attr(
    path: &Path,
    location: &hdf5::Location,
    name: &str,
) -> Result<String, DatasetError> {
    let attr = h5(
        path,
        &format!("opening attribute {name}"),
        location.attr(name),
    )?;
    let value: VarLenUnicode = h5(
        path,
        &format!("reading attribute {name}"),
        attr.read_scalar(),
    )?;
    Ok(value.as_str().to_string())
}

fn write_matrix(
    path: &Path,
    group: &hdf5::Group,
    name: &str,
    rows: usize,
    cols: usize,
    values: &[f64],
) -> Result<(), DatasetError> {
    let array = ndarray::ArrayView2::from_shape((rows, cols), values).map_err(|e| {
        DatasetError::Format {
            path: path.to_path_buf(),
            message: format!("{name}: {e}"),
        }
    })?;
    h5(
        path,
        &format!("writing {name}"),
        group.new_dataset_builder().with_data(&array).create(name),
    )
    .map(|_| ())
}

fn write_columns(
    path: &Path,
    group: &hdf5::Group,
    columns: &BTreeMap<String, Column>,
    steps: usize,
    level: u8,
) -> Result<(), DatasetError> {
    for (key, column) in columns {
        if column.steps() != steps {
            return Err(DatasetError::Format {
                path: path.to_path_buf(),
                message: format!("{key}: {} steps, episode has {steps}", column.steps()),
            });
        }
        match column {
            Column::LowDim { width, values } => {
                write_matrix(path, group, key, steps, *width, values)?
            }
            Column::Image {
                height,
                width,
                channels,
                pixels,
            } => {
                let array =
                    ndarray::ArrayView4::from_shape((steps, *height, *width, *channels), pixels)
                        .map_err(|e| DatasetError::Format {
                            path: path.to_path_buf(),
                            message: format!("{key}: {e}"),
                        })?;
                let chunk_steps = steps.clamp(1, 16);
                h5(
                    path,
                    &format!("writing image {key}"),
                    group
                        .new_dataset_builder()
                        .with_data(&array)
                        .chunk((chunk_steps, *height, *width, *channels))
                        .deflate(level)
                        .create(key.as_str()),
                )?;
            }
        }
    }
    Ok(())
}

/// Episode bytes on disk before compression, for the free-space check.
pub fn estimated_bytes(episode: &Episode) -> u64 {
    let columns: usize = episode
        .obs
        .values()
        .map(|c| match c {
            Column::LowDim { values, .. } => values.len() * 8,
            Column::Image { pixels, .. } => pixels.len(),
        })
        .sum();
    let state_width = episode.states.first().map_or(0, Vec::len);
    let per_step = 2 * 7 * 8 + state_width * 8 + 8 + 1;
    (2 * columns + episode.len() * per_step + episode.input_stream.rows.len() * 8 + 4096) as u64
}

fn demo_index(name: &str) -> Option<usize> {
    name.strip_prefix("demo_")?.parse().ok()
}

/// Validation demos of a sorted list: every tenth (positions 9, 19, ...), or the last one when
/// that selects none of two or more. Deterministic, so appending keeps earlier choices.
fn split_valid(names: &[String]) -> (Vec<String>, Vec<String>) {
    let mut valid: Vec<String> = names
        .iter()
        .enumerate()
        .filter(|(p, _)| p % 10 == 9)
        .map(|(_, n)| n.clone())
        .collect();
    if valid.is_empty() && names.len() >= 2 {
        valid.push(names[names.len() - 1].clone());
    }
    let train = names
        .iter()
        .filter(|n| !valid.contains(n))
        .cloned()
        .collect();
    (train, valid)
}

/// robomimic's filter keys for the demo names given (sorted by index).
pub fn masks(sorted_demo_names: &[String]) -> BTreeMap<String, Vec<String>> {
    let mut out = BTreeMap::new();
    let (train, valid) = split_valid(sorted_demo_names);
    out.insert("train".to_string(), train);
    out.insert("valid".to_string(), valid);
    for percent in [20usize, 50] {
        let count = (sorted_demo_names.len() * percent).div_ceil(100);
        let subset = sorted_demo_names[..count].to_vec();
        let (train, valid) = split_valid(&subset);
        out.insert(format!("{percent}_percent"), subset);
        out.insert(format!("{percent}_percent_train"), train);
        out.insert(format!("{percent}_percent_valid"), valid);
    }
    out
}

/// How a `DatasetWriter` writes.
#[derive(Clone, Debug, PartialEq)]
pub struct WriterOptions {
    /// gzip level for image observations (0-9). 1 by default: for 84x84 observations it halves
    /// the write time of level 4 (61 vs 121 ms for a 60-step two-camera episode, obs and
    /// next_obs) for files 18 % instead of 15 % of the raw size.
    pub image_compression_level: u8,
    /// Free bytes required beyond twice the episode's size before it is written.
    pub min_free_bytes: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            image_compression_level: 1,
            min_free_bytes: MIN_FREE_BYTES,
        }
    }
}

/// Appends episodes to a robomimic dataset. The file is open only while an episode is written.
#[derive(Debug)]
pub struct DatasetWriter {
    path: PathBuf,
    next_demo: usize,
    next_rejected: usize,
    options: WriterOptions,
}

impl DatasetWriter {
    /// Opens `path` for appending (numbering continues after its highest `demo_N`), or creates
    /// it with `env_args` (robomimic's JSON: env_name, env_version, type, env_kwargs).
    pub fn open_or_create(path: &Path, env_args: &serde_json::Value) -> Result<Self, DatasetError> {
        Self::open_or_create_with(path, env_args, WriterOptions::default())
    }

    pub fn open_or_create_with(
        path: &Path,
        env_args: &serde_json::Value,
        options: WriterOptions,
    ) -> Result<Self, DatasetError> {
        preflight_with_reserve(path, 0, options.min_free_bytes)?;
        let mut writer = Self {
            path: path.to_path_buf(),
            next_demo: 0,
            next_rejected: 0,
            options,
        };
        if path.exists() {
            let file = h5(path, "opening", hdf5::File::open_rw(path))?;
            let data = h5(path, "opening /data", file.group("data"))?;
            let version = read_string_attr(path, &data, "ds4d_format_version").unwrap_or_default();
            if !version.is_empty() && version != FORMAT_VERSION {
                return Err(DatasetError::Format {
                    path: path.to_path_buf(),
                    message: format!("format {version}, this ds4d writes {FORMAT_VERSION}"),
                });
            }
            let names = h5(path, "listing /data", data.member_names())?;
            writer.next_demo = names
                .iter()
                .filter_map(|n| demo_index(n))
                .max()
                .map_or(0, |m| m + 1);
            if let Ok(rejected) = file.group("rejected") {
                let names = h5(path, "listing /rejected", rejected.member_names())?;
                writer.next_rejected = names
                    .iter()
                    .filter_map(|n| n.strip_prefix("attempt_")?.parse::<usize>().ok())
                    .max()
                    .map_or(0, |m| m + 1);
            }
        } else {
            let file = h5(path, "creating", hdf5::File::create_excl(path))?;
            let data = h5(path, "creating /data", file.create_group("data"))?;
            write_string_attr(path, &data, "env_args", &env_args.to_string())?;
            write_string_attr(path, &data, "ds4d_format_version", FORMAT_VERSION)?;
            write_scalar_attr(path, &data, "total", 0i64)?;
            h5(path, "creating /mask", file.create_group("mask"))?;
            h5(path, "flushing", file.flush())?;
            drop(file);
            sync_file(path)?;
        }
        Ok(writer)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Name the next demonstration will get.
    pub fn next_demo_name(&self) -> String {
        format!("demo_{}", self.next_demo)
    }

    /// Writes a successful episode as the next `demo_N`, updates `total` and the masks, and
    /// returns once it is on disk. On error nothing of the episode remains in the file and the
    /// caller still holds the episode (e.g. to save it elsewhere).
    pub fn write_demo(&mut self, episode: &Episode) -> Result<String, DatasetError> {
        let name = self.next_demo_name();
        self.write_episode(episode, "data", &name, None)?;
        self.next_demo += 1;
        Ok(name)
    }

    /// Name the next rejected attempt will get (`attempt_N`).
    pub fn next_rejected_name(&self) -> String {
        format!("attempt_{}", self.next_rejected)
    }

    /// Keeps a failed or discarded episode under `/rejected/attempt_N` with its reason.
    pub fn write_rejected(
        &mut self,
        episode: &Episode,
        rejection: &Rejection,
    ) -> Result<String, DatasetError> {
        let name = self.next_rejected_name();
        self.write_episode(episode, "rejected", &name, Some(rejection))?;
        self.next_rejected += 1;
        Ok(name)
    }

    fn write_episode(
        &self,
        episode: &Episode,
        parent: &str,
        name: &str,
        rejection: Option<&Rejection>,
    ) -> Result<(), DatasetError> {
        if episode.is_empty() {
            return Err(DatasetError::EmptyEpisode);
        }
        let path = &self.path;
        let needed = estimated_bytes(episode).saturating_mul(2);
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let free = free_bytes(dir)?;
        let reserve = self.options.min_free_bytes;
        if free < needed.saturating_add(reserve) {
            return Err(DatasetError::NoSpace {
                path: path.clone(),
                free_bytes: free,
                needed_bytes: needed + reserve,
            });
        }
        let file = h5(path, "opening", hdf5::File::open_rw(path))?;
        let parent_group = match file.group(parent) {
            Ok(g) => g,
            Err(_) => h5(
                path,
                &format!("creating /{parent}"),
                file.create_group(parent),
            )?,
        };
        let result = self.write_group(&file, &parent_group, episode, name, rejection);
        if result.is_err() {
            // leave no half-written episode behind
            let _ = parent_group.unlink(name);
            let _ = file.flush();
            return result;
        }
        h5(path, "flushing", file.flush())?;
        drop(parent_group);
        drop(file);
        sync_file(path)
    }

    fn write_group(
        &self,
        file: &hdf5::File,
        parent: &hdf5::Group,
        episode: &Episode,
        name: &str,
        rejection: Option<&Rejection>,
    ) -> Result<(), DatasetError> {
        let path = &self.path;
        let n = episode.len();
        let group = h5(path, &format!("creating {name}"), parent.create_group(name))?;
        let flat = |rows: &[[f64; 7]]| rows.iter().flatten().copied().collect::<Vec<f64>>();
        write_matrix(path, &group, "actions", n, 7, &flat(&episode.actions))?;
        write_matrix(
            path,
            &group,
            "actions_abs",
            n,
            7,
            &flat(&episode.actions_abs),
        )?;
        let state_width = episode.states.first().map_or(0, Vec::len);
        let states: Vec<f64> = episode.states.iter().flatten().copied().collect();
        write_matrix(path, &group, "states", n, state_width, &states)?;
        h5(
            path,
            "writing rewards",
            group
                .new_dataset_builder()
                .with_data(&episode.rewards)
                .create("rewards"),
        )?;
        let dones: Vec<u8> = episode.dones.iter().map(|&d| u8::from(d)).collect();
        h5(
            path,
            "writing dones",
            group
                .new_dataset_builder()
                .with_data(&dones)
                .create("dones"),
        )?;
        let obs = h5(path, "creating obs", group.create_group("obs"))?;
        write_columns(
            path,
            &obs,
            &episode.obs,
            n,
            self.options.image_compression_level,
        )?;
        let next_obs = h5(path, "creating next_obs", group.create_group("next_obs"))?;
        write_columns(
            path,
            &next_obs,
            &episode.next_obs,
            n,
            self.options.image_compression_level,
        )?;
        let stream = &episode.input_stream;
        write_matrix(
            path,
            &group,
            "input_stream",
            stream.len(),
            stream.columns.len(),
            &stream.rows,
        )?;
        let input = h5(path, "opening input_stream", group.dataset("input_stream"))?;
        write_string_attr(
            path,
            &input,
            "columns",
            &serde_json::to_string(&stream.columns).unwrap_or_default(),
        )?;
        if !episode.step_wall_s.is_empty() {
            if episode.step_wall_s.len() != n {
                return Err(DatasetError::Format {
                    path: path.clone(),
                    message: format!(
                        "step_wall_s has {} entries, episode has {n} steps",
                        episode.step_wall_s.len()
                    ),
                });
            }
            h5(
                path,
                "writing step_wall_s",
                group
                    .new_dataset_builder()
                    .with_data(&episode.step_wall_s)
                    .create("step_wall_s"),
            )?;
        }
        if let Some(final_state) = &episode.final_state {
            if final_state.len() != state_width {
                return Err(DatasetError::Format {
                    path: path.clone(),
                    message: format!(
                        "final_state has {} values, states have {state_width}",
                        final_state.len()
                    ),
                });
            }
            h5(
                path,
                "writing final_state",
                group
                    .new_dataset_builder()
                    .with_data(final_state.as_slice())
                    .create("final_state"),
            )?;
        }
        // metadata
        let meta = &episode.meta;
        write_scalar_attr(path, &group, "num_samples", n as i64)?;
        write_string_attr(path, &group, "task", &meta.task)?;
        write_scalar_attr(path, &group, "seed", meta.seed)?;
        write_string_attr(path, &group, "operator", &meta.operator)?;
        write_string_attr(path, &group, "interface", &meta.interface)?;
        write_scalar_attr(
            path,
            &group,
            // the seed paper's lambda (teleoperation motion scale); NaN when none applies
            "lambda",
            meta.motion_scale.unwrap_or(f64::NAN),
        )?;
        if let Some(std) = meta.action_noise_std {
            write_scalar_attr(path, &group, "action_noise_std", std)?;
        }
        write_scalar_attr(path, &group, "started_unix_s", meta.started_unix_s)?;
        write_scalar_attr(path, &group, "ended_unix_s", meta.ended_unix_s)?;
        write_scalar_attr(path, &group, "control_rate_hz", meta.control_rate_hz)?;
        write_scalar_attr(path, &group, "late_steps", meta.late_steps as i64)?;
        write_scalar_attr(path, &group, "max_step_gap_s", meta.max_step_gap_s)?;
        write_scalar_attr(
            path,
            &group,
            "mean_step_period_s",
            mean_period_s(&episode.step_wall_s),
        )?;
        // the loop fell behind its rate during this episode: flagged, never hidden
        write_scalar_attr(path, &group, "control_late", u8::from(meta.late_steps > 0))?;
        write_string_attr(path, &group, "ds4d_version", &meta.ds4d_version)?;
        write_scalar_attr(path, &group, "success", u8::from(episode.success))?;
        if let Some(trial) = &meta.study_trial {
            write_string_attr(path, &group, "study_trial_json", &trial.to_string())?;
            if let Some(fields) = trial.as_object() {
                for (key, value) in fields {
                    if let Some(x) = value.as_f64() {
                        write_scalar_attr(path, &group, &format!("study_{key}"), x)?;
                    }
                }
            }
        }
        if let Some(rejection) = rejection {
            write_string_attr(path, &group, "rejection", rejection.kind())?;
            write_string_attr(path, &group, "reason", rejection.reason())?;
            return Ok(());
        }
        // robomimic's totals and filter keys
        let data = h5(path, "opening /data", file.group("data"))?;
        let mut demos: Vec<(usize, String)> = h5(path, "listing /data", data.member_names())?
            .into_iter()
            .filter_map(|n| Some((demo_index(&n)?, n)))
            .collect();
        demos.sort();
        let names: Vec<String> = demos.into_iter().map(|(_, n)| n).collect();
        let mut total = 0i64;
        for demo in &names {
            let g = h5(path, "opening a demo", data.group(demo))?;
            let attr = h5(path, "reading num_samples", g.attr("num_samples"))?;
            total += h5(path, "reading num_samples", attr.read_scalar::<i64>())?;
        }
        write_scalar_attr(path, &data, "total", total)?;
        let mask = match file.group("mask") {
            Ok(g) => g,
            Err(_) => h5(path, "creating /mask", file.create_group("mask"))?,
        };
        for (filter, members) in masks(&names) {
            if mask.link_exists(&filter) {
                h5(
                    path,
                    &format!("replacing mask {filter}"),
                    mask.unlink(&filter),
                )?;
            }
            let encoded = members
                .iter()
                .map(|m| FixedAscii::<32>::from_ascii(m.as_bytes()))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| DatasetError::Format {
                    path: path.clone(),
                    message: format!("mask {filter}: {e}"),
                })?;
            h5(
                path,
                &format!("writing mask {filter}"),
                mask.new_dataset_builder()
                    .with_data(&encoded)
                    .create(filter.as_str()),
            )?;
        }
        Ok(())
    }
}

/// Mean period between consecutive timed steps (NaN with fewer than two).
fn mean_period_s(step_wall_s: &[f64]) -> f64 {
    match (step_wall_s.first(), step_wall_s.last()) {
        (Some(first), Some(last)) if step_wall_s.len() >= 2 => {
            (last - first) / (step_wall_s.len() - 1) as f64
        }
        _ => f64::NAN,
    }
}

fn sync_file(path: &Path) -> Result<(), DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    file.sync_all().map_err(|e| DatasetError::Io {
        path: path.to_path_buf(),
        message: format!("fsync: {e}"),
    })
}

/// What `ds4d dataset info` shows about one demonstration.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DemoSummary {
    pub name: String,
    pub num_samples: i64,
    pub success: bool,
    pub operator: String,
    pub interface: String,
    pub task: String,
    pub seed: u64,
    /// Control steps that came late (the loop fell behind its rate); 0 for untimed episodes.
    pub late_steps: i64,
}

/// A failed or discarded attempt under `/rejected`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RejectedSummary {
    pub name: String,
    pub num_samples: i64,
    /// `failed` or `discarded`.
    pub rejection: String,
    pub reason: String,
    pub operator: String,
    pub seed: u64,
}

/// A dataset's contents at a glance.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DatasetSummary {
    pub env_args: serde_json::Value,
    pub format_version: String,
    pub total: i64,
    pub demos: Vec<DemoSummary>,
    pub rejected: usize,
    pub rejected_attempts: Vec<RejectedSummary>,
    pub masks: BTreeMap<String, usize>,
}

/// Reads the summary of a dataset file.
pub fn read_summary(path: &Path) -> Result<DatasetSummary, DatasetError> {
    let file = h5(path, "opening", hdf5::File::open(path))?;
    let data = h5(path, "opening /data", file.group("data"))?;
    let env_args_text = read_string_attr(path, &data, "env_args")?;
    let env_args = serde_json::from_str(&env_args_text).map_err(|e| DatasetError::Format {
        path: path.to_path_buf(),
        message: format!("env_args is not JSON: {e}"),
    })?;
    let format_version = read_string_attr(path, &data, "ds4d_format_version").unwrap_or_default();
    let total = h5(
        path,
        "reading total",
        data.attr("total").and_then(|a| a.read_scalar::<i64>()),
    )?;
    let mut demos: Vec<(usize, DemoSummary)> = Vec::new();
    for name in h5(path, "listing /data", data.member_names())? {
        let Some(index) = demo_index(&name) else {
            continue;
        };
        let g = h5(path, &format!("opening {name}"), data.group(&name))?;
        let num_samples = h5(
            path,
            "reading num_samples",
            g.attr("num_samples").and_then(|a| a.read_scalar::<i64>()),
        )?;
        let success = g
            .attr("success")
            .and_then(|a| a.read_scalar::<u8>())
            .map(|s| s != 0)
            .unwrap_or(true);
        let text = |key: &str| read_string_attr(path, &g, key).unwrap_or_default();
        demos.push((
            index,
            DemoSummary {
                name: name.clone(),
                num_samples,
                success,
                operator: text("operator"),
                interface: text("interface"),
                task: text("task"),
                seed: g
                    .attr("seed")
                    .and_then(|a| a.read_scalar::<u64>())
                    .unwrap_or(0),
                late_steps: g
                    .attr("late_steps")
                    .and_then(|a| a.read_scalar::<i64>())
                    .unwrap_or(0),
            },
        ));
    }
    demos.sort_by_key(|(i, _)| *i);
    let mut rejected_attempts: Vec<(usize, RejectedSummary)> = Vec::new();
    if let Ok(rejected) = file.group("rejected") {
        for name in h5(path, "listing /rejected", rejected.member_names())? {
            let g = h5(path, &format!("opening {name}"), rejected.group(&name))?;
            let text = |key: &str| read_string_attr(path, &g, key).unwrap_or_default();
            let index = name
                .strip_prefix("attempt_")
                .and_then(|n| n.parse().ok())
                .unwrap_or(usize::MAX);
            rejected_attempts.push((
                index,
                RejectedSummary {
                    name: name.clone(),
                    num_samples: g
                        .attr("num_samples")
                        .and_then(|a| a.read_scalar::<i64>())
                        .unwrap_or(0),
                    rejection: text("rejection"),
                    reason: text("reason"),
                    operator: text("operator"),
                    seed: g
                        .attr("seed")
                        .and_then(|a| a.read_scalar::<u64>())
                        .unwrap_or(0),
                },
            ));
        }
    }
    rejected_attempts.sort_by_key(|(i, _)| *i);
    let rejected = rejected_attempts.len();
    let mut masks = BTreeMap::new();
    if let Ok(mask) = file.group("mask") {
        for name in h5(path, "listing /mask", mask.member_names())? {
            let len = h5(path, "reading a mask", mask.dataset(&name))?
                .shape()
                .first()
                .copied()
                .unwrap_or(0);
            masks.insert(name, len);
        }
    }
    Ok(DatasetSummary {
        env_args,
        format_version,
        total,
        demos: demos.into_iter().map(|(_, d)| d).collect(),
        rejected,
        rejected_attempts: rejected_attempts.into_iter().map(|(_, r)| r).collect(),
        masks,
    })
}

/// One stored demonstration, as replay and image extraction need it.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredDemo {
    pub name: String,
    pub task: String,
    pub seed: u64,
    pub success: bool,
    pub actions: Vec<[f64; 7]>,
    pub actions_abs: Vec<[f64; 7]>,
    pub states: Vec<Vec<f64>>,
    /// The state after the last action, when the file has it (`final_state`).
    pub final_state: Option<Vec<f64>>,
    pub rewards: Vec<f64>,
    /// Low-dim observation columns (images are not read).
    pub obs: BTreeMap<String, Column>,
    pub next_obs: BTreeMap<String, Column>,
}

/// The `demo_N` names of a dataset, sorted by N (robomimic's order).
pub fn demo_names(path: &Path) -> Result<Vec<String>, DatasetError> {
    let file = h5(path, "opening", hdf5::File::open(path))?;
    let data = h5(path, "opening /data", file.group("data"))?;
    let mut demos: Vec<(usize, String)> = h5(path, "listing /data", data.member_names())?
        .into_iter()
        .filter_map(|n| Some((demo_index(&n)?, n)))
        .collect();
    demos.sort();
    Ok(demos.into_iter().map(|(_, n)| n).collect())
}

/// The `env_args` JSON of a dataset.
pub fn read_env_args(path: &Path) -> Result<serde_json::Value, DatasetError> {
    let file = h5(path, "opening", hdf5::File::open(path))?;
    let data = h5(path, "opening /data", file.group("data"))?;
    let text = read_string_attr(path, &data, "env_args")?;
    serde_json::from_str(&text).map_err(|e| DatasetError::Format {
        path: path.to_path_buf(),
        message: format!("env_args is not JSON: {e}"),
    })
}

fn read_rows7(path: &Path, group: &hdf5::Group, name: &str) -> Result<Vec<[f64; 7]>, DatasetError> {
    let array: ndarray::Array2<f64> = h5(
        path,
        &format!("reading {name}"),
        group.dataset(name).and_then(|d| d.read_2d()),
    )?;
    if array.ncols() != 7 {
        return Err(DatasetError::Format {
            path: path.to_path_buf(),
            message: format!("{name} has {} columns, not 7", array.ncols()),
        });
    }
    Ok(array
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2], r[3], r[4], r[5], r[6]])
        .collect())
}

fn read_low_dim(
    path: &Path,
    group: &hdf5::Group,
) -> Result<BTreeMap<String, Column>, DatasetError> {
    let mut out = BTreeMap::new();
    for key in h5(path, "listing observations", group.member_names())? {
        let dataset = h5(path, &format!("opening {key}"), group.dataset(&key))?;
        if dataset.ndim() != 2 {
            continue;
        }
        let array: ndarray::Array2<f64> = h5(path, &format!("reading {key}"), dataset.read_2d())?;
        let width = array.ncols();
        out.insert(
            key,
            Column::LowDim {
                width,
                values: array.iter().copied().collect(),
            },
        );
    }
    Ok(out)
}

/// The image observations of one demonstration (`obs/<key>` datasets of shape (N, H, W, C),
/// uint8) and its `dones` (all false but the last when the file has none).
pub fn read_demo_images_and_dones(
    path: &Path,
    name: &str,
) -> Result<(BTreeMap<String, Column>, Vec<bool>), DatasetError> {
    let file = h5(path, "opening", hdf5::File::open(path))?;
    let g = h5(
        path,
        &format!("opening {name}"),
        file.group(&format!("data/{name}")),
    )?;
    let mut images = BTreeMap::new();
    if let Ok(obs) = g.group("obs") {
        for key in h5(path, "listing observations", obs.member_names())? {
            let dataset = h5(path, &format!("opening {key}"), obs.dataset(&key))?;
            let shape = dataset.shape();
            if shape.len() != 4 {
                continue;
            }
            let pixels: Vec<u8> = h5(path, &format!("reading {key}"), dataset.read_raw())?;
            images.insert(
                key,
                Column::Image {
                    height: shape[1],
                    width: shape[2],
                    channels: shape[3],
                    pixels,
                },
            );
        }
    }
    let steps = h5(
        path,
        "reading actions",
        g.dataset("actions").map(|d| d.shape()),
    )?
    .first()
    .copied()
    .unwrap_or(0);
    let dones: Vec<bool> = if g.link_exists("dones") {
        let raw: Vec<u8> = h5(
            path,
            "reading dones",
            g.dataset("dones").and_then(|d| d.read_raw()),
        )?;
        raw.into_iter().map(|d| d != 0).collect()
    } else {
        (0..steps).map(|k| k + 1 == steps).collect()
    };
    if dones.len() != steps {
        return Err(DatasetError::Format {
            path: path.to_path_buf(),
            message: format!("{name}: {} dones for {steps} actions", dones.len()),
        });
    }
    Ok((images, dones))
}

/// Reads one demonstration (`demo_N` under `/data`).
pub fn read_demo(path: &Path, name: &str) -> Result<StoredDemo, DatasetError> {
    let file = h5(path, "opening", hdf5::File::open(path))?;
    let g = h5(
        path,
        &format!("opening {name}"),
        file.group(&format!("data/{name}")),
    )?;
    let states: ndarray::Array2<f64> = h5(
        path,
        "reading states",
        g.dataset("states").and_then(|d| d.read_2d()),
    )?;
    let rewards: Vec<f64> = h5(
        path,
        "reading rewards",
        g.dataset("rewards").and_then(|d| d.read_raw()),
    )?;
    let actions = read_rows7(path, &g, "actions")?;
    let actions_abs = if g.link_exists("actions_abs") {
        read_rows7(path, &g, "actions_abs")?
    } else {
        Vec::new()
    };
    let obs = match g.group("obs") {
        Ok(o) => read_low_dim(path, &o)?,
        Err(_) => BTreeMap::new(),
    };
    let next_obs = match g.group("next_obs") {
        Ok(o) => read_low_dim(path, &o)?,
        Err(_) => BTreeMap::new(),
    };
    if states.nrows() != actions.len() {
        return Err(DatasetError::Format {
            path: path.to_path_buf(),
            message: format!(
                "{name}: {} states for {} actions",
                states.nrows(),
                actions.len()
            ),
        });
    }
    Ok(StoredDemo {
        name: name.to_string(),
        task: read_string_attr(path, &g, "task").unwrap_or_default(),
        seed: g
            .attr("seed")
            .and_then(|a| a.read_scalar::<u64>())
            .unwrap_or(0),
        success: g
            .attr("success")
            .and_then(|a| a.read_scalar::<u8>())
            .map(|s| s != 0)
            .unwrap_or(true),
        actions,
        actions_abs,
        states: states.rows().into_iter().map(|r| r.to_vec()).collect(),
        final_state: if g.link_exists("final_state") {
            Some(h5(
                path,
                "reading final_state",
                g.dataset("final_state").and_then(|d| d.read_raw()),
            )?)
        } else {
            None
        },
        rewards,
        obs,
        next_obs,
    })
}

/// Adds (or replaces) observation columns of one demonstration — `obs` and `next_obs` — and
/// optionally replaces `env_args`, in one open-write-flush-close-fsync cycle: a crash leaves the
/// demo either without the new keys or with all of them. Images are chunked and compressed.
pub fn write_observation_columns(
    path: &Path,
    demo: &str,
    obs: &BTreeMap<String, Column>,
    next_obs: &BTreeMap<String, Column>,
    env_args: Option<&serde_json::Value>,
    image_compression_level: u8,
) -> Result<(), DatasetError> {
    let file = h5(path, "opening", hdf5::File::open_rw(path))?;
    let g = h5(
        path,
        &format!("opening {demo}"),
        file.group(&format!("data/{demo}")),
    )?;
    let n = h5(
        path,
        "reading num_samples",
        g.attr("num_samples").and_then(|a| a.read_scalar::<i64>()),
    )? as usize;
    for (group_name, columns) in [("obs", obs), ("next_obs", next_obs)] {
        let group = match g.group(group_name) {
            Ok(o) => o,
            Err(_) => h5(path, "creating obs", g.create_group(group_name))?,
        };
        for key in columns.keys() {
            if group.link_exists(key) {
                h5(path, &format!("replacing {key}"), group.unlink(key))?;
            }
        }
        write_columns(path, &group, columns, n, image_compression_level)?;
    }
    if let Some(env_args) = env_args {
        let data = h5(path, "opening /data", file.group("data"))?;
        write_string_attr(path, &data, "env_args", &env_args.to_string())?;
    }
    h5(path, "flushing", file.flush())?;
    drop(g);
    drop(file);
    sync_file(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_split_90_10_and_take_leading_subsets() {
        let names: Vec<String> = (0..25).map(|i| format!("demo_{i}")).collect();
        let m = masks(&names);
        assert_eq!(m["valid"], ["demo_9", "demo_19"]);
        assert_eq!(m["train"].len(), 23);
        assert_eq!(m["20_percent"].len(), 5);
        assert_eq!(m["20_percent_valid"], ["demo_4"]);
        assert_eq!(m["50_percent"].len(), 13);
        assert_eq!(m["50_percent_valid"], ["demo_9"]);
        assert_eq!(masks(&names[..1])["valid"].len(), 0);
    }
}
