//! `regen xarm ...`: the xArm7 bridge tools — a simulated controller and a probe of a controller.

use std::io::Write;
use std::net::IpAddr;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Subcommand};
use serde::Serialize;

use crate::errors::BadInput;
use crate::ui::Ui;
use crate::xarm::client::{ArmStatus, ClientConfig, XarmClient};
use crate::xarm::codec::report::ReportKind;
use crate::xarm::controller::{ControllerConfig, SimController};

/// `regen xarm` subcommands.
#[derive(Debug, Subcommand)]
pub enum XarmCommand {
    /// Run a simulated xArm7 controller (private TCP protocol + report streams) until killed.
    SimController(SimControllerArgs),
    /// Connect to a controller with our client; print version, SN, state, mode, joints and pose.
    Probe(ProbeArgs),
}

/// `regen xarm sim-controller` flags.
#[derive(Debug, Args)]
pub struct SimControllerArgs {
    /// Control port (502 on hardware; ports below 1024 need root; 0 = any free port).
    #[arg(long, default_value_t = 502)]
    port: u16,
    /// Report ports of the normal, rich and real streams (0 = any free port).
    #[arg(long, value_delimiter = ',', default_value = "30001,30002,30003")]
    report_ports: Vec<u16>,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// TCP offset along the flange's z axis at power-up, mm (172 = the xArm Gripper's TCP).
    #[arg(long, default_value_t = 0.0)]
    tcp_offset_z: f32,
    /// Stop after this many seconds (default: run until killed or Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
    /// Log connections and rejected frames on stderr.
    #[arg(long)]
    verbose: bool,
}

/// `regen xarm probe` flags.
#[derive(Debug, Args)]
pub struct ProbeArgs {
    /// The controller: HOST or HOST:PORT (control port 502 by default).
    #[arg(long)]
    robot: String,
    /// Report ports of the normal, rich and real streams (the probe reads normal and real).
    #[arg(long, value_delimiter = ',', default_value = "30001,30002,30003")]
    report_ports: Vec<u16>,
    /// Reply timeout, seconds.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
}

/// Runs an `xarm` subcommand.
pub fn run(cmd: XarmCommand, ui: &Ui) -> anyhow::Result<()> {
    match cmd {
        XarmCommand::SimController(a) => sim_controller(&a, ui),
        XarmCommand::Probe(a) => probe(&a, ui),
    }
}

fn report_ports(ports: &[u16]) -> anyhow::Result<[u16; 3]> {
    <[u16; 3]>::try_from(ports).map_err(|_| {
        BadInput(format!("--report-ports takes three ports (normal,rich,real), got {}", ports.len())).into()
    })
}

#[derive(Serialize)]
struct Listening {
    host: String,
    control_port: u16,
    report_ports: ReportPorts,
}

#[derive(Serialize)]
struct ReportPorts {
    normal: u16,
    rich: u16,
    real: u16,
}

fn sim_controller(a: &SimControllerArgs, ui: &Ui) -> anyhow::Result<()> {
    let ports = report_ports(&a.report_ports)?;
    if !a.tcp_offset_z.is_finite() {
        return Err(BadInput("--tcp-offset-z must be a finite number of mm".into()).into());
    }
    let mut cfg = ControllerConfig {
        host: a.host,
        control_port: a.port,
        report_ports: ports,
        verbose: a.verbose,
        ..ControllerConfig::default()
    };
    cfg.arm.tcp_offset[2] = a.tcp_offset_z;
    let sim = SimController::start(cfg).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::PermissionDenied {
            " (ports below 1024 need root; pick another with --port)"
        } else {
            ""
        };
        anyhow::anyhow!("{e}{hint}")
    })?;
    let port = |k: ReportKind| sim.report_addr(k).port();
    let info = Listening {
        host: a.host.to_string(),
        control_port: sim.control_addr().port(),
        report_ports: ReportPorts {
            normal: port(ReportKind::Normal),
            rich: port(ReportKind::Rich),
            real: port(ReportKind::Real),
        },
    };
    if ui.json {
        // One compact line, flushed at once: scripts read the chosen ports from it.
        println!("{}", serde_json::to_string(&info)?);
    } else {
        println!(
            "xArm7 simulated controller on {}: control {}, reports normal {}, rich {}, real {} (Ctrl-C to stop)",
            info.host,
            info.control_port,
            info.report_ports.normal,
            info.report_ports.rich,
            info.report_ports.real
        );
    }
    let _ = std::io::stdout().flush();
    let uds = format!("/tmp/xarmcontroller_uds_{}", info.control_port);
    if std::path::Path::new(&uds).exists() {
        ui.notice(
            None,
            &format!("note: {uds} exists; the Python SDK tries it before TCP (pass forbid_uds=True)"),
        );
    }
    let start = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(100));
        if a.seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            break;
        }
    }
    sim.shutdown();
    Ok(())
}

/// `HOST` or `HOST:PORT` (a bare IPv6 address has no port; `[v6]:port` has one).
fn split_robot(robot: &str) -> anyhow::Result<(String, u16)> {
    let bad = || BadInput(format!("--robot {robot:?}: expected HOST or HOST:PORT"));
    if robot.is_empty() {
        return Err(bad().into());
    }
    if let Some(rest) = robot.strip_prefix('[') {
        let (host, tail) = rest.split_once(']').ok_or_else(bad)?;
        let port = match tail.strip_prefix(':') {
            Some(p) => p.parse().map_err(|_| bad())?,
            None if tail.is_empty() => 502,
            None => return Err(bad().into()),
        };
        return Ok((host.to_string(), port));
    }
    match robot.rsplit_once(':') {
        Some((host, port)) if !host.contains(':') => {
            let port = port.parse().map_err(|_| bad())?;
            if host.is_empty() {
                return Err(bad().into());
            }
            Ok((host.to_string(), port))
        }
        _ => Ok((robot.to_string(), 502)),
    }
}

#[derive(Serialize)]
struct ProbeSummary {
    robot: String,
    version: String,
    firmware: String,
    arm_sn: String,
    control_box_sn: String,
    state: u8,
    mode: u8,
    error: u8,
    warn: u8,
    cmd_num: u16,
    joints_rad: [f32; 7],
    position_mm: [f32; 3],
    rpy_rad: [f32; 3],
    report: ArmStatus,
}

fn probe(a: &ProbeArgs, ui: &Ui) -> anyhow::Result<()> {
    let (host, port) = split_robot(&a.robot)?;
    let ports = report_ports(&a.report_ports)?;
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        return Err(BadInput("--timeout must be a positive number of seconds".into()).into());
    }
    let t = Duration::from_secs_f64(a.timeout);
    let cfg = ClientConfig {
        control_port: port,
        reports: vec![(ReportKind::Real, ports[2]), (ReportKind::Normal, ports[0])],
        connect_timeout: t,
        request_timeout: t,
        ..ClientConfig::default()
    };
    let client = XarmClient::connect(&host, cfg).with_context(|| format!("connecting to {host}:{port}"))?;
    let sn = client.robot_sn()?;
    let state = client.state()?;
    let (error, warn) = client.error_warn()?;
    let cmd_num = client.cmd_num()?;
    let joints = client.joints()?;
    let pose = client.pose()?;
    let report =
        client.wait_status(t, |s| s.frames.iter().all(|&n| n > 0)).unwrap_or_else(|_| client.status());
    let v = client.version().clone();
    let (ma, mi, re) = v.firmware;
    let summary = ProbeSummary {
        robot: format!("{host}:{port}"),
        version: v.to_string(),
        firmware: format!("{ma}.{mi}.{re}"),
        arm_sn: sn.arm,
        control_box_sn: sn.control_box,
        state,
        mode: report.mode,
        error: error.map_or(0, |e| e.code()),
        warn: warn.map_or(0, |w| w.code()),
        cmd_num,
        joints_rad: joints,
        position_mm: [pose[0], pose[1], pose[2]],
        rpy_rad: [pose[3], pose[4], pose[5]],
        report,
    };
    client.close();
    ui.result(&summary, || {
        let s = &summary;
        let deg =
            |v: &[f32]| v.iter().map(|x| format!("{:.2}", x.to_degrees())).collect::<Vec<_>>().join(", ");
        ui.line(None, &format!("robot      {}", s.robot));
        ui.line(None, &format!("version    {} (firmware {})", s.version, s.firmware));
        ui.line(None, &format!("serials    arm {}, control box {}", s.arm_sn, s.control_box_sn));
        let err = error.map_or_else(|| "none".to_string(), |e| e.to_string());
        let wrn = warn.map_or_else(|| "none".to_string(), |w| w.to_string());
        ui.line(
            None,
            &format!(
                "state      {} (mode {}), error {err}, warning {wrn}, queued {}",
                s.state, s.mode, s.cmd_num
            ),
        );
        ui.line(None, &format!("joints     [{}] deg", deg(&s.joints_rad)));
        ui.line(
            None,
            &format!(
                "tcp        [{:.2}, {:.2}, {:.2}] mm, rpy [{}] deg",
                s.position_mm[0],
                s.position_mm[1],
                s.position_mm[2],
                deg(&s.rpy_rad)
            ),
        );
        ui.line(None, &format!("reports    {:?} frames (real, normal)", s.report.frames));
    })
}

#[cfg(test)]
mod tests {
    use super::split_robot;

    #[test]
    fn robot_addresses_parse() {
        assert_eq!(split_robot("192.168.1.10").unwrap(), ("192.168.1.10".into(), 502));
        assert_eq!(split_robot("localhost:15020").unwrap(), ("localhost".into(), 15020));
        assert_eq!(split_robot("[::1]:600").unwrap(), ("::1".into(), 600));
        assert_eq!(split_robot("::1").unwrap(), ("::1".into(), 502));
        assert!(split_robot("host:notaport").is_err());
        assert!(split_robot(":502").is_err());
        assert!(split_robot("").is_err());
    }
}
