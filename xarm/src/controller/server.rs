//! The simulated controller's sockets: the control listener (one thread per connection), the
//! three report listeners (one streaming thread per subscriber, at the report's rate), and the
//! physics thread that steps the arm in real time.

use std::io::{self, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::arm::{Arm, ArmConfig, FeedbackSink};
use super::dispatch::Session;
use crate::codec::frame::{FrameBuffer, Request};
use crate::codec::report::ReportKind;

/// Where and how the simulated controller listens.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Address to bind (127.0.0.1 by default).
    pub host: IpAddr,
    /// Control port (502 on hardware; 0 = any free port).
    pub control_port: u16,
    /// Report ports for normal, rich and real reports (30001–30003; 0 = any free port).
    pub report_ports: [u16; 3],
    /// Report rates, Hz, in the same order (5, 5, 100 as on hardware).
    pub report_rates_hz: [f64; 3],
    /// Physics steps per second.
    pub tick_hz: f64,
    /// Most simultaneous connections per port; more are closed at once.
    pub max_clients: usize,
    /// Print connection events and rejected frames on stderr.
    pub verbose: bool,
    /// The arm.
    pub arm: ArmConfig,
}

impl Default for ControllerConfig {
    /// The hardware's ports on 127.0.0.1 (port 502 needs root or CAP_NET_BIND_SERVICE).
    fn default() -> Self {
        ControllerConfig {
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            control_port: 502,
            report_ports: ReportKind::ALL.map(ReportKind::standard_port),
            report_rates_hz: ReportKind::ALL.map(ReportKind::rate_hz),
            tick_hz: 250.0,
            max_clients: 16,
            verbose: false,
            arm: ArmConfig::default(),
        }
    }
}

impl ControllerConfig {
    /// Every port chosen by the OS on 127.0.0.1 (for tests).
    pub fn ephemeral() -> ControllerConfig {
        ControllerConfig { control_port: 0, report_ports: [0; 3], ..ControllerConfig::default() }
    }
}

struct Shared {
    arm: Mutex<Arm>,
    stop: AtomicBool,
    verbose: bool,
}

impl Shared {
    /// The arm, even if a thread panicked while holding it (the state is still consistent
    /// enough to serve the other clients).
    fn arm(&self) -> MutexGuard<'_, Arm> {
        self.arm.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn log(&self, msg: &str) {
        if self.verbose {
            eprintln!("sim-controller: {msg}");
        }
    }
}

/// The write half of a control connection, shared by replies and feedback frames.
struct StreamSink(Mutex<TcpStream>);

impl FeedbackSink for StreamSink {
    fn send(&self, frame: &[u8]) {
        let mut s = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let _ = s.write_all(frame);
    }
}

/// A running simulated controller. Dropping it stops every thread it started.
pub struct SimController {
    shared: Arc<Shared>,
    control: SocketAddr,
    reports: [SocketAddr; 3],
    threads: Vec<JoinHandle<()>>,
}

impl SimController {
    /// Binds every port, then starts the physics, control and report threads.
    pub fn start(cfg: ControllerConfig) -> io::Result<SimController> {
        let bind = |port: u16, what: &str| {
            TcpListener::bind((cfg.host, port)).map_err(|e| {
                io::Error::new(e.kind(), format!("cannot listen on {}:{port} ({what}): {e}", cfg.host))
            })
        };
        let control = bind(cfg.control_port, "control")?;
        let reports = [
            bind(cfg.report_ports[0], "normal report")?,
            bind(cfg.report_ports[1], "rich report")?,
            bind(cfg.report_ports[2], "real report")?,
        ];
        let shared = Arc::new(Shared {
            arm: Mutex::new(Arm::new(cfg.arm.clone())),
            stop: AtomicBool::new(false),
            verbose: cfg.verbose,
        });
        let control_addr = control.local_addr()?;
        let report_addrs = [reports[0].local_addr()?, reports[1].local_addr()?, reports[2].local_addr()?];
        let mut threads = Vec::new();
        let s = shared.clone();
        let tick = Duration::from_secs_f64(1.0 / cfg.tick_hz.clamp(10.0, 2000.0));
        threads.push(spawn("xarm-physics", move || physics(&s, tick))?);
        let s = shared.clone();
        let max = cfg.max_clients;
        threads.push(spawn("xarm-control", move || accept(&s, control, max, serve_control))?);
        for ((listener, kind), rate) in reports.into_iter().zip(ReportKind::ALL).zip(cfg.report_rates_hz) {
            let s = shared.clone();
            let period = Duration::from_secs_f64(1.0 / rate.clamp(0.5, 1000.0));
            let serve = move |sh: &Arc<Shared>, stream: TcpStream| serve_report(sh, stream, kind, period);
            threads.push(spawn("xarm-report", move || accept(&s, listener, max, serve))?);
        }
        Ok(SimController { shared, control: control_addr, reports: report_addrs, threads })
    }

    /// The control socket's address.
    pub fn control_addr(&self) -> SocketAddr {
        self.control
    }

    /// The address of a report stream.
    pub fn report_addr(&self, kind: ReportKind) -> SocketAddr {
        self.reports[ReportKind::ALL.iter().position(|k| *k == kind).unwrap_or(0)]
    }

    /// Runs `f` on the arm (for tests and tools: press the e-stop, read the joints…).
    pub fn with_arm<R>(&self, f: impl FnOnce(&mut Arm) -> R) -> R {
        f(&mut self.shared.arm())
    }

    /// Stops every thread and waits for the listeners and the physics thread.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for SimController {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> io::Result<JoinHandle<()>> {
    std::thread::Builder::new().name(name.into()).spawn(f)
}

fn physics(shared: &Shared, tick: Duration) {
    let mut last = Instant::now();
    while !shared.stopped() {
        std::thread::sleep(tick);
        let now = Instant::now();
        let dt = (now - last).as_secs_f64().min(0.05);
        last = now;
        let feedback = {
            let mut arm = shared.arm();
            arm.step(dt);
            arm.take_feedback()
        };
        for (sink, frame) in feedback {
            sink.send(&frame);
        }
    }
}

/// Accepts connections until stopped, one thread each, at most `max` at a time.
fn accept<F>(shared: &Arc<Shared>, listener: TcpListener, max: usize, serve: F)
where
    F: Fn(&Arc<Shared>, TcpStream) + Clone + Send + 'static,
{
    if listener.set_nonblocking(true).is_err() {
        return;
    }
    let live = Arc::new(AtomicUsize::new(0));
    while !shared.stopped() {
        match listener.accept() {
            Ok((stream, peer)) => {
                if live.load(Ordering::Relaxed) >= max || stream.set_nonblocking(false).is_err() {
                    shared.log(&format!("refusing {peer}: too many clients"));
                    continue;
                }
                shared.log(&format!("client {peer} connected to {:?}", listener.local_addr().ok()));
                live.fetch_add(1, Ordering::Relaxed);
                let (s, l, f) = (shared.clone(), live.clone(), serve.clone());
                let started = spawn("xarm-client", move || {
                    f(&s, stream);
                    l.fetch_sub(1, Ordering::Relaxed);
                });
                if started.is_err() {
                    live.fetch_sub(1, Ordering::Relaxed);
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(10)),
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

fn serve_control(shared: &Arc<Shared>, mut stream: TcpStream) {
    let peer = stream.peer_addr().map(|a| a.to_string()).unwrap_or_default();
    let _ = stream.set_nodelay(true);
    if stream.set_read_timeout(Some(Duration::from_millis(100))).is_err() {
        return;
    }
    let Ok(writer) = stream.try_clone() else { return };
    let _ = writer.set_write_timeout(Some(Duration::from_secs(1)));
    let sink = Arc::new(StreamSink(Mutex::new(writer)));
    let mut session = Session { feedback_mask: 0, sink: Some(sink.clone()) };
    let mut frames = FrameBuffer::new();
    let mut chunk = [0u8; 2048];
    while !shared.stopped() {
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => frames.push(&chunk[..n]),
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(_) => break,
        }
        loop {
            let frame = match frames.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) => {
                    // No delimiter to resynchronise on: drop this client, keep serving the others.
                    shared.log(&format!("closing {peer}: {e}"));
                    return;
                }
            };
            let Ok(req) = Request::decode(&frame) else { return };
            let reply = shared.arm().handle(&req, &mut session);
            if let Some(resp) = reply {
                match resp.encode() {
                    Ok(bytes) => sink.send(&bytes),
                    Err(e) => shared.log(&format!("reply to {peer} not encodable: {e}")),
                }
            }
        }
    }
    shared.log(&format!("client {peer} left"));
}

fn serve_report(shared: &Arc<Shared>, stream: TcpStream, kind: ReportKind, period: Duration) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    let mut stream = stream;
    let mut next = Instant::now();
    while !shared.stopped() {
        let frame = shared.arm().report(kind).encode();
        if stream.write_all(&frame).is_err() {
            break;
        }
        next += period;
        let now = Instant::now();
        if next > now {
            // Sleep in slices so that a shutdown is noticed quickly.
            while Instant::now() < next && !shared.stopped() {
                std::thread::sleep((next - Instant::now()).min(Duration::from_millis(50)));
            }
        } else {
            next = now;
        }
    }
}
