//! Recording: episodes in memory (`episode`) and robomimic HDF5 datasets on disk (`dataset`),
//! written so that a crash loses at most the episode in progress; LeRobot v3.0 datasets made
//! from them (`lerobot`, its cameras as H.264 through `video`).

pub mod dataset;
pub mod episode;
pub mod lerobot;
pub mod video;

pub use dataset::{
    DatasetError, DatasetSummary, DatasetWriter, StoredDemo, WriterOptions, demo_names, preflight,
    read_demo, read_demo_images_and_dones, read_env_args, read_summary, write_observation_columns,
};
pub use episode::{
    Column, Episode, EpisodeMeta, EpisodeMonitor, EpisodeOutcome, InputStream, ObsValue,
    Observation, Rejection,
};
