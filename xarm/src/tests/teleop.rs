//! Keyboard teleoperation: keys become per-tick impulses (summed, clamped), the gripper toggles,
//! speed scales, Enter and `x` end the episode, and `reset` starts a new one.

use std::io::Write;
use std::time::{Duration, Instant};

use crate::teleop::KeyboardTeleop;

/// Waits until the reader thread has seen everything written (the end key is the marker).
fn settle(t: &KeyboardTeleop) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while t.finished().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn keys_become_actions() {
    let (reader, mut writer) = std::io::pipe().unwrap();
    let t = KeyboardTeleop::new(reader, 16);
    writer.write_all(b"www").unwrap();
    writer.write_all(b"\n").unwrap();
    settle(&t);
    let a = t.next_action();
    assert!((a[0] - 0.9).abs() < 1e-6 && a[1..6].iter().all(|v| *v == 0.0), "{a:?}");
    assert_eq!(a[6], -1.0, "gripper open");
    assert_eq!(t.next_action()[0], 0.0, "impulses are consumed by one tick");
    assert_eq!(t.finished(), Some(true));

    t.reset();
    assert_eq!(t.finished(), None);
    // Space closes the gripper; '+' speeds up (0.45 per press); many presses clamp at 1.
    writer.write_all(b" +dffffff").unwrap();
    writer.write_all(b"x\n").unwrap();
    settle(&t);
    let a = t.next_action();
    assert!((a[1] + 0.45).abs() < 1e-6, "{a:?}");
    assert_eq!(a[2], -1.0, "clamped");
    assert_eq!(a[6], 1.0, "gripper closed");
    assert_eq!(t.finished(), Some(false), "x came first");
    // Yaw keys and unknown bytes.
    t.reset();
    writer.write_all(b"q?e e\n").unwrap();
    settle(&t);
    let a = t.next_action();
    assert!((a[5] + 0.45).abs() < 1e-6, "one q and two e at 0.45: {a:?}");
    assert_eq!(a[6], 1.0, "space toggled the gripper again after reset opened it");
}
