//! H.264 MP4 files from RGB frames, through the system's `ffmpeg` (libx264 and its mp4 muxer):
//! raw rgb24 frames are piped into one encoder process per file, which writes yuv420p, constant
//! frame rate, first frame at time 0, no B-frames and a short GOP (random access for training).
//!
//! `ffmpeg` is found as `$DS4D_FFMPEG` or on `PATH` (Debian: `apt install ffmpeg`, whose
//! libx264 build this is tested with). Nothing here parses or writes a container by hand.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

/// The codec name LeRobot's `info.json` gives H.264 (`video.codec`).
pub const H264_CODEC: &str = "h264";
pub const PIXEL_FORMAT: &str = "yuv420p";

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error(
        "H.264 video needs ffmpeg with libx264 ({program}: {message}); install it (Debian: \
         apt install ffmpeg), point $DS4D_FFMPEG at one, or export with --video none"
    )]
    NoEncoder { program: String, message: String },
    #[error("{path}: {message}")]
    Encode { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
}

/// How the frames are encoded.
#[derive(Clone, Debug, PartialEq)]
pub struct H264Settings {
    /// x264's constant rate factor: 0 lossless, 23 its default, 51 worst.
    pub crf: u8,
    /// Frames from one keyframe to the next (LeRobot's writer uses 2).
    pub gop: u32,
    /// x264's speed/size preset.
    pub preset: String,
}

impl Default for H264Settings {
    fn default() -> Self {
        Self {
            crf: 18,
            gop: 2,
            preset: "veryfast".into(),
        }
    }
}

/// The ffmpeg program to run.
pub fn ffmpeg_program() -> PathBuf {
    std::env::var_os("DS4D_FFMPEG")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("ffmpeg"))
}

/// Checks that ffmpeg runs and has libx264, before anything is written.
pub fn check_encoder() -> Result<(), VideoError> {
    let program = ffmpeg_program();
    let no_encoder = |message: String| VideoError::NoEncoder {
        program: program.display().to_string(),
        message,
    };
    let output = Command::new(&program)
        .args(["-hide_banner", "-loglevel", "error", "-encoders"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| no_encoder(e.to_string()))?;
    if !output.status.success() {
        return Err(no_encoder(format!("exited with {}", output.status)));
    }
    let encoders = String::from_utf8_lossy(&output.stdout);
    if !encoders
        .lines()
        .any(|line| line.split_whitespace().nth(1) == Some("libx264"))
    {
        return Err(no_encoder("it has no libx264 encoder".into()));
    }
    Ok(())
}

/// One MP4 file being written: frames go in one at a time, `finish` closes it.
#[derive(Debug)]
pub struct Mp4Writer {
    path: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    stderr: Option<std::thread::JoinHandle<String>>,
    frame_bytes: usize,
    frames: usize,
}

impl Mp4Writer {
    /// Starts an encoder writing `path` (replaced if it exists) for frames of `width` x `height`
    /// RGB pixels at `fps`. Both sizes must be even (yuv420p halves the chroma planes).
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: u32,
        settings: &H264Settings,
    ) -> Result<Self, VideoError> {
        if width == 0 || height == 0 || width % 2 == 1 || height % 2 == 1 {
            return Err(VideoError::Invalid(format!(
                "H.264 in yuv420p needs an even image size, not {width}x{height} (export with \
                 --video none)"
            )));
        }
        if fps == 0 {
            return Err(VideoError::Invalid("fps must be at least 1".into()));
        }
        if settings.crf > 51 || settings.gop == 0 {
            return Err(VideoError::Invalid(format!(
                "crf {} (0-51) or gop {} (at least 1) out of range",
                settings.crf, settings.gop
            )));
        }
        let encode_error = |message: String| VideoError::Encode {
            path: path.to_path_buf(),
            message,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| encode_error(e.to_string()))?;
        }
        let program = ffmpeg_program();
        let mut child = Command::new(&program)
            .args(["-hide_banner", "-nostdin", "-nostats", "-loglevel", "error"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-video_size", &format!("{width}x{height}")])
            .args(["-framerate", &fps.to_string(), "-i", "pipe:0"])
            .args(["-c:v", "libx264", "-preset", &settings.preset])
            .args(["-crf", &settings.crf.to_string()])
            .args(["-g", &settings.gop.to_string(), "-bf", "0"])
            .args(["-pix_fmt", PIXEL_FORMAT])
            .args(["-movflags", "+faststart", "-f", "mp4", "-y"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| VideoError::NoEncoder {
                program: program.display().to_string(),
                message: e.to_string(),
            })?;
        let stdin = child.stdin.take();
        // drained on a thread, so a talkative encoder never blocks on a full pipe
        let stderr = child.stderr.take().map(|mut pipe| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = pipe.read_to_string(&mut text);
                text
            })
        });
        Ok(Self {
            path: path.to_path_buf(),
            child,
            stdin,
            stderr,
            frame_bytes: width * height * 3,
            frames: 0,
        })
    }

    /// Frames written so far: the next frame's presentation time is `frames / fps`.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The file's size on disk now (the encoder buffers, so it lags the frames).
    pub fn bytes_on_disk(&self) -> u64 {
        std::fs::metadata(&self.path).map_or(0, |m| m.len())
    }

    /// Appends frames: `rgb` holds whole frames, rows top to bottom.
    pub fn write_frames(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        if !rgb.len().is_multiple_of(self.frame_bytes) {
            return Err(VideoError::Invalid(format!(
                "{}: {} bytes are not whole frames of {}",
                self.path.display(),
                rgb.len(),
                self.frame_bytes
            )));
        }
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(self.failure("the encoder's input is closed".into()));
        };
        if let Err(e) = stdin.write_all(rgb) {
            // the encoder died: its own words say why
            self.stdin = None;
            let _ = self.child.wait();
            let said = self.stderr.take().and_then(|h| h.join().ok());
            return Err(self.failure(format!(
                "writing frames: {e}{}",
                said.map(|s| format!("; ffmpeg: {}", s.trim()))
                    .unwrap_or_default()
            )));
        }
        self.frames += rgb.len() / self.frame_bytes;
        Ok(())
    }

    fn failure(&self, message: String) -> VideoError {
        VideoError::Encode {
            path: self.path.clone(),
            message,
        }
    }

    /// Ends the stream, waits for the encoder and syncs the file; the number of frames.
    pub fn finish(mut self) -> Result<usize, VideoError> {
        drop(self.stdin.take());
        let status = self
            .child
            .wait()
            .map_err(|e| self.failure(format!("waiting for ffmpeg: {e}")))?;
        let said = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        if !status.success() {
            return Err(self.failure(format!("ffmpeg {status}: {}", said.trim())));
        }
        std::fs::File::open(&self.path)
            .and_then(|f| f.sync_all())
            .map_err(|e| self.failure(e.to_string()))?;
        Ok(self.frames)
    }
}

impl Drop for Mp4Writer {
    fn drop(&mut self) {
        // not finished (an error elsewhere): stop the encoder, leave no process behind
        if self.stdin.is_some() {
            drop(self.stdin.take());
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_sizes_and_bad_settings_are_refused_before_anything_runs() {
        let path = std::env::temp_dir().join("ds4d-video-never-written.mp4");
        let settings = H264Settings::default();
        for (w, h) in [(85, 84), (84, 83), (0, 84)] {
            let e = Mp4Writer::create(&path, w, h, 20, &settings).err().unwrap();
            assert!(e.to_string().contains("even image size"), "{e}");
        }
        let bad = H264Settings {
            crf: 60,
            ..H264Settings::default()
        };
        assert!(Mp4Writer::create(&path, 84, 84, 20, &bad).is_err());
        assert!(Mp4Writer::create(&path, 84, 84, 0, &settings).is_err());
        assert!(!path.exists());
    }
}
