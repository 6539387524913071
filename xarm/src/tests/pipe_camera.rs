//! The frame-pipe camera source with shell commands standing in for cameras: the latest frame of
//! each command is returned, a command that ends stops the source, one that never writes a frame
//! is refused at start, and dropping the source does not hang on a running pipeline.

use std::time::{Duration, Instant};

use crate::bridge::CameraSource;
use crate::client::ArmStatus;
use crate::pipe_camera::PipeCameras;

/// A shell loop writing `res`² RGB frames filled with byte `fill` every 10 ms.
fn frames_of(fill: char, res: u32) -> String {
    format!("while true; do head -c {} /dev/zero | tr '\\0' '{fill}'; sleep 0.01; done", res * res * 3)
}

#[test]
fn the_latest_frame_of_each_camera_is_returned_fresh() {
    let mut cams =
        PipeCameras::spawn(&frames_of('A', 8), &frames_of('B', 8), 8, Duration::from_secs(5)).unwrap();
    let status = ArmStatus::default();
    for _ in 0..5 {
        let f = cams.frames(&status, 8).unwrap();
        assert_eq!((f.agentview.width, f.agentview.height, f.wrist.width), (8, 8, 8));
        assert!(f.agentview.data.iter().all(|&b| b == b'A'), "front frame content");
        assert!(f.wrist.data.iter().all(|&b| b == b'B'), "wrist frame content");
        assert!(f.captured.elapsed() < Duration::from_millis(500), "frame age {:?}", f.captured.elapsed());
        assert!(f.gripper_units.is_none());
        std::thread::sleep(Duration::from_millis(30));
    }
    // The model's resolution must match the frames.
    assert!(cams.frames(&status, 16).is_err());
    let t0 = Instant::now();
    drop(cams);
    assert!(t0.elapsed() < Duration::from_secs(2), "dropping took {:?}", t0.elapsed());
}

#[test]
fn a_camera_command_that_ends_stops_the_source() {
    let one = "head -c 192 /dev/zero; sleep 0.5";
    let mut cams = PipeCameras::spawn(one, &frames_of('B', 8), 8, Duration::from_secs(5)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let err = loop {
        match cams.frames(&ArmStatus::default(), 8) {
            Err(e) => break e.to_string(),
            Ok(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
            Ok(_) => panic!("the source kept returning frames after its command ended"),
        }
    };
    assert!(err.contains("agentview") && err.contains("ended"), "{err}");
}

#[test]
fn a_camera_that_never_delivers_is_refused_at_start() {
    let t0 = Instant::now();
    let e = PipeCameras::spawn("sleep 30", &frames_of('B', 8), 8, Duration::from_millis(300)).err().unwrap();
    assert!(e.to_string().contains("no frame"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(3), "refused after {:?}", t0.elapsed());
}
