//! A real-camera [`CameraSource`]: two external commands (one per camera) that write raw RGB24
//! frames of `resolution`² pixels to their standard output, back to back, as fast as the camera
//! delivers them. A reader thread per camera keeps only the latest frame and the time it
//! arrived, so a slow model never sees a backlog, and a stalled camera shows up as a stale
//! frame (the watchdog holds the arm). A command that exits or fails makes [`frames`] an error,
//! which stops the run.
//!
//! Any camera `ffmpeg` can open works this way, with no extra Rust dependency; `{res}` in the
//! command is replaced by the model's resolution. A V4L2 USB camera, centre-cropped and scaled:
//!
//! ```text
//! ffmpeg -loglevel error -f v4l2 -framerate 30 -i /dev/video0 \
//!   -vf "crop='min(iw,ih)':'min(iw,ih)',scale={res}:{res}" -pix_fmt rgb24 -f rawvideo -
//! ```
//!
//! The capture time is when the frame's last byte arrived, which is later than the exposure by
//! the camera's and the encoder's latency; budget for it in `stale_camera_ms`.
//!
//! [`frames`]: CameraSource::frames

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use regen_core::data::Image;

use super::bridge::{CameraSource, Frames};
use super::client::ArmStatus;
use super::error::XarmError;

/// The latest frame of one camera, or why there will be no more.
#[derive(Default)]
struct Latest {
    frame: Option<(Image, Instant)>,
    ended: Option<String>,
}

/// One camera command and its reader thread.
struct Stream {
    name: &'static str,
    child: Child,
    latest: Arc<Mutex<Latest>>,
    reader: Option<JoinHandle<()>>,
}

impl Stream {
    fn spawn(name: &'static str, command: &str, res: u32) -> Result<Stream, XarmError> {
        let cmd = command.replace("{res}", &res.to_string());
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(&cmd)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            // Its own process group, so that dropping the camera stops the whole pipeline.
            .process_group(0)
            .spawn()
            .map_err(|e| XarmError::Camera(format!("cannot start the {name} camera command {cmd:?}: {e}")))?;
        let mut out =
            child.stdout.take().ok_or_else(|| XarmError::Camera(format!("no stdout for {name}")))?;
        let latest = Arc::new(Mutex::new(Latest::default()));
        let sink = latest.clone();
        let reader = std::thread::Builder::new().name(format!("camera-{name}")).spawn(move || {
            let mut buf = vec![0u8; (res * res * 3) as usize];
            let end = loop {
                match out.read_exact(&mut buf) {
                    Ok(()) => {
                        let mut img = Image::new(res, res);
                        img.data.copy_from_slice(&buf);
                        let mut l = sink.lock().unwrap_or_else(|p| p.into_inner());
                        l.frame = Some((img, Instant::now()));
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                        break "the command ended".to_string();
                    }
                    Err(e) => break format!("read error: {e}"),
                }
            };
            sink.lock().unwrap_or_else(|p| p.into_inner()).ended = Some(end);
        })?;
        Ok(Stream { name, child, latest, reader: Some(reader) })
    }

    fn latest(&self) -> Result<Option<(Image, Instant)>, XarmError> {
        let l = self.latest.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(why) = &l.ended {
            return Err(XarmError::Camera(format!("{}: {why}", self.name)));
        }
        Ok(l.frame.clone())
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        let group = format!("-{}", self.child.id());
        let _ = Command::new("kill").args(["-TERM", "--", &group]).stderr(Stdio::null()).status();
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

/// Front and wrist cameras read from two frame-writing commands (see the module docs).
pub struct PipeCameras {
    agentview: Stream,
    wrist: Stream,
}

impl PipeCameras {
    /// Starts both commands and waits up to `first_frame` for a frame from each.
    pub fn spawn(
        agentview_cmd: &str,
        wrist_cmd: &str,
        resolution: u32,
        first_frame: Duration,
    ) -> Result<PipeCameras, XarmError> {
        if resolution == 0 {
            return Err(XarmError::Camera("camera resolution must be positive".into()));
        }
        let cams = PipeCameras {
            agentview: Stream::spawn("agentview", agentview_cmd, resolution)?,
            wrist: Stream::spawn("wrist", wrist_cmd, resolution)?,
        };
        let deadline = Instant::now() + first_frame;
        loop {
            if cams.agentview.latest()?.is_some() && cams.wrist.latest()?.is_some() {
                return Ok(cams);
            }
            if Instant::now() >= deadline {
                return Err(XarmError::Camera(format!(
                    "no frame from both camera commands within {} ms",
                    first_frame.as_millis()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl CameraSource for PipeCameras {
    fn frames(&mut self, _status: &ArmStatus, resolution: u32) -> Result<Frames, XarmError> {
        let (Some((agentview, ta)), Some((wrist, tw))) = (self.agentview.latest()?, self.wrist.latest()?)
        else {
            return Err(XarmError::Camera("no camera frame yet".into()));
        };
        if agentview.width != resolution || wrist.width != resolution {
            return Err(XarmError::Camera(format!(
                "the cameras give {}x{} frames, the model wants {resolution}x{resolution}",
                agentview.width, agentview.height
            )));
        }
        // The older of the two decides staleness.
        Ok(Frames { agentview, wrist, captured: ta.min(tw), gripper_units: None })
    }
}
