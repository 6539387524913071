//! `regen xarm sim-controller` and `regen xarm probe` as processes: free ports, the JSON port
//! line, the probe's summary (pose = our FK of the joints), and the one-line error contract.

mod common;

use std::net::TcpListener;

use regen_core::sim::kinematics::{READY_JOINTS, flange_pose};

fn ports(v: &serde_json::Value) -> (String, String) {
    (v["control_port"].to_string(), common::report_ports_arg(v))
}

#[test]
fn probe_reads_the_simulated_controller() {
    let (_sim, v) = common::start_sim_controller();
    assert_eq!(v["host"], "127.0.0.1");
    let (control, reports) = ports(&v);
    for p in [&v["control_port"], &v["report_ports"]["normal"], &v["report_ports"]["real"]] {
        assert!(p.as_u64().unwrap() >= 1024, "a free high port: {p}");
    }
    let robot = format!("127.0.0.1:{control}");
    let s = common::json_ok(&["--json", "xarm", "probe", "--robot", &robot, "--report-ports", &reports]);
    assert_eq!(s["version"], "7,7,XS1304,AC1303,v2.5.5");
    assert_eq!(s["firmware"], "2.5.5");
    assert!(s["arm_sn"].as_str().unwrap().starts_with("XS1304"));
    assert_eq!((s["state"].as_u64(), s["mode"].as_u64(), s["error"].as_u64()), (Some(4), Some(0), Some(0)));
    let q: Vec<f32> =
        s["joints_rad"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
    let q: [f32; 7] = q.try_into().unwrap();
    assert!(q.iter().zip(READY_JOINTS).all(|(a, b)| (a - b).abs() < 1e-6), "power-up posture: {q:?}");
    let fk = flange_pose(&q).pos * 1000.0;
    let p = &s["position_mm"];
    for (i, want) in [fk.x, fk.y, fk.z].into_iter().enumerate() {
        assert!((p[i].as_f64().unwrap() as f32 - want).abs() < 1e-3, "position {p} vs FK {fk:?}");
    }
    assert!(s["report"]["frames"].as_array().unwrap().iter().all(|n| n.as_u64().unwrap() > 0));
    // Human output.
    let out = common::regen(&["xarm", "probe", "--robot", &robot, "--report-ports", &reports]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let text = common::stdout(&out);
    assert!(text.contains("7,7,XS1304,AC1303,v2.5.5") && text.contains("state      4"), "{text}");
}

#[test]
fn sim_controller_stops_by_itself_and_reports_its_ports() {
    let out = common::regen(&[
        "xarm",
        "sim-controller",
        "--port",
        "0",
        "--report-ports",
        "0,0,0",
        "--seconds",
        "0.3",
    ]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let text = common::stdout(&out);
    assert!(text.starts_with("xArm7 simulated controller on 127.0.0.1: control "), "{text}");
}

#[test]
fn bad_input_and_unreachable_controllers_are_one_error_line() {
    let line = common::assert_fails(&["xarm", "probe", "--robot", "127.0.0.1:notaport"], 2);
    assert!(line.contains("HOST:PORT"), "{line}");
    common::assert_fails(&["xarm", "probe", "--robot", "127.0.0.1", "--report-ports", "1,2"], 2);
    common::assert_fails(&["xarm", "sim-controller", "--report-ports", "0,0"], 2);
    // Nothing listens on a port we just released: a runtime error (exit 1).
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let line = common::assert_fails(&["xarm", "probe", "--robot", &format!("127.0.0.1:{port}")], 1);
    assert!(line.contains("connecting to 127.0.0.1"), "{line}");
    // A busy port.
    let busy = TcpListener::bind("127.0.0.1:0").unwrap();
    let p = busy.local_addr().unwrap().port().to_string();
    let line = common::assert_fails(&["xarm", "sim-controller", "--port", &p, "--report-ports", "0,0,0"], 1);
    assert!(line.contains("cannot listen on 127.0.0.1"), "{line}");
}
