//! Keyboard teleoperation for `regen xarm record`: keys typed on a terminal become actions, one
//! per control tick, through the same loop, safety layer and watchdog as a policy.
//!
//! | key | action |
//! |---|---|
//! | `w` / `s` | +x / −x (away from / towards the robot base) |
//! | `a` / `d` | +y / −y |
//! | `r` / `f` | up / down |
//! | `q` / `e` | yaw left / right |
//! | space | close / open the gripper (toggles) |
//! | `+` / `-` | faster / slower (×1.5, within 0.05–1) |
//! | Enter | end the episode: done (the task succeeded, unless a simulated scene says otherwise) |
//! | `x` | end the episode: failed |
//!
//! A terminal sends no key releases, only repeats while a key is held, so each key press is an
//! impulse for the next tick: `speed` (default 0.3, i.e. 15 mm or 0.15 rad per tick at 15 Hz) per
//! press, summed over the presses since the last tick and clamped to [-1, 1]. On a terminal the
//! keys are read unbuffered (`stty -icanon -echo`, restored on drop); from a pipe they are read as
//! they come (scripted tests).

use std::io::{IsTerminal, Read};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

use regen_core::data::Observation;
use regen_core::wam::{ActionChunk, Policy, PredictOptions};

/// What the keys asked for since the last tick.
#[derive(Debug)]
struct Keys {
    impulse: [f32; 6],
    gripper_closed: bool,
    speed: f32,
    finished: Option<bool>,
}

/// Keyboard teleoperation as a [`Policy`] (one action per call).
pub struct KeyboardTeleop {
    keys: Arc<Mutex<Keys>>,
    resolution: u32,
    restore_tty: Option<String>,
}

impl KeyboardTeleop {
    /// Reads keys from `input` on a background thread (until it ends); observations are expected
    /// at `resolution` (they are recorded, not used to choose actions).
    pub fn new(input: impl Read + Send + 'static, resolution: u32) -> KeyboardTeleop {
        let keys = Arc::new(Mutex::new(Keys {
            impulse: [0.0; 6],
            gripper_closed: false,
            speed: 0.3,
            finished: None,
        }));
        let sink = keys.clone();
        std::thread::spawn(move || {
            let mut input = input;
            let mut byte = [0u8; 1];
            while let Ok(1) = input.read(&mut byte) {
                let mut k = sink.lock().unwrap_or_else(|p| p.into_inner());
                press(&mut k, byte[0]);
            }
        });
        KeyboardTeleop { keys, resolution, restore_tty: None }
    }

    /// Keys from the process's standard input; on a terminal, switched to unbuffered, unechoed
    /// input until this is dropped.
    pub fn stdin(resolution: u32) -> KeyboardTeleop {
        let restore_tty = if std::io::stdin().is_terminal() { raw_tty() } else { None };
        let mut t = KeyboardTeleop::new(std::io::stdin(), resolution);
        t.restore_tty = restore_tty;
        t
    }

    /// `Some(done)` once Enter (true) or `x` (false) was pressed.
    pub fn finished(&self) -> Option<bool> {
        self.keys.lock().unwrap_or_else(|p| p.into_inner()).finished
    }

    /// Starts a new episode: forgets the end key, pending impulses and the gripper state (open).
    pub fn reset(&self) {
        let mut k = self.keys.lock().unwrap_or_else(|p| p.into_inner());
        (k.finished, k.impulse, k.gripper_closed) = (None, [0.0; 6], false);
    }

    /// The next tick's action (consumes the impulses since the last one).
    pub fn next_action(&self) -> [f32; 7] {
        let mut k = self.keys.lock().unwrap_or_else(|p| p.into_inner());
        let i = std::mem::take(&mut k.impulse);
        let g = if k.gripper_closed { 1.0 } else { -1.0 };
        [i[0], i[1], i[2], i[3], i[4], i[5], g].map(|v| v.clamp(-1.0, 1.0))
    }
}

fn press(k: &mut Keys, key: u8) {
    let axis = match key {
        b'w' => Some((0, 1.0)),
        b's' => Some((0, -1.0)),
        b'a' => Some((1, 1.0)),
        b'd' => Some((1, -1.0)),
        b'r' => Some((2, 1.0)),
        b'f' => Some((2, -1.0)),
        b'q' => Some((5, 1.0)),
        b'e' => Some((5, -1.0)),
        _ => None,
    };
    if let Some((i, sign)) = axis {
        k.impulse[i] += sign * k.speed;
        return;
    }
    match key {
        b' ' => k.gripper_closed = !k.gripper_closed,
        b'+' => k.speed = (k.speed * 1.5).min(1.0),
        b'-' => k.speed = (k.speed / 1.5).max(0.05),
        b'\n' | b'\r' => k.finished = k.finished.or(Some(true)),
        b'x' => k.finished = k.finished.or(Some(false)),
        _ => {}
    }
}

/// Unbuffered, unechoed terminal input; returns the settings to restore.
fn raw_tty() -> Option<String> {
    let saved = Command::new("stty").arg("-g").stdin(Stdio::inherit()).output().ok()?;
    let saved = String::from_utf8(saved.stdout).ok()?.trim().to_string();
    let ok = Command::new("stty").args(["-icanon", "-echo", "min", "1"]).stdin(Stdio::inherit()).status();
    ok.is_ok_and(|s| s.success()).then_some(saved)
}

impl Drop for KeyboardTeleop {
    fn drop(&mut self) {
        if let Some(saved) = &self.restore_tty {
            let _ = Command::new("stty").arg(saved).stdin(Stdio::inherit()).status();
        }
    }
}

impl Policy for KeyboardTeleop {
    fn resolution(&self) -> u32 {
        self.resolution
    }

    fn act(
        &self,
        obs: &[Observation],
        _instructions: &[&str],
        _opts: &PredictOptions,
        _seeds: &[u64],
    ) -> regen_core::Result<Vec<ActionChunk>> {
        Ok(obs.iter().map(|_| ActionChunk { actions: vec![self.next_action()], value: None }).collect())
    }
}
