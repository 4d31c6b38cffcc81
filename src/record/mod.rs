//! Recording: episodes in memory (`episode`) and robomimic HDF5 datasets on disk (`dataset`),
//! written so that a crash loses at most the episode in progress.

pub mod dataset;
pub mod episode;

pub use dataset::{
    DatasetError, DatasetSummary, DatasetWriter, StoredDemo, WriterOptions, demo_names, preflight,
    read_demo, read_env_args, read_summary, write_observation_columns,
};
pub use episode::{
    Column, Episode, EpisodeMeta, EpisodeMonitor, EpisodeOutcome, InputStream, ObsValue,
    Observation, Rejection,
};
