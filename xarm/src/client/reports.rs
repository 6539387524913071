//! The report-stream reader of [`XarmClient`](super::XarmClient): one thread per subscribed
//! stream keeps the shared [`ArmStatus`] current.

use std::io::{self, Read};
use std::net::{SocketAddr, TcpStream};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::{ArmStatus, lock};
use crate::codec::report::{Report, ReportBuffer, ReportKind};

/// Reads one report stream until stopped; reconnects after errors or 3 s of silence.
pub(super) fn report_loop(
    first: TcpStream,
    addr: SocketAddr,
    kind: ReportKind,
    index: usize,
    status: &Mutex<ArmStatus>,
    stop: &AtomicBool,
    connect_timeout: Duration,
) {
    let mut stream = Some(first);
    while !stop.load(Ordering::Relaxed) {
        let Some(mut s) = stream.take().or_else(|| TcpStream::connect_timeout(&addr, connect_timeout).ok())
        else {
            std::thread::sleep(Duration::from_millis(500));
            continue;
        };
        if s.set_read_timeout(Some(Duration::from_millis(200))).is_err() {
            continue;
        }
        let mut buf = ReportBuffer::new();
        let mut chunk = [0u8; 4096];
        let mut last = Instant::now();
        while !stop.load(Ordering::Relaxed) && last.elapsed() < Duration::from_secs(3) {
            match s.read(&mut chunk) {
                Ok(0) => break,
                Ok(n) => buf.push(&chunk[..n]),
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => continue,
                Err(_) => break,
            }
            let mut broken = false;
            loop {
                match buf.next_frame() {
                    Ok(Some(frame)) => {
                        if let Ok(r) = Report::decode(kind, &frame) {
                            let mut st = lock(status);
                            st.apply(&r);
                            if let Some(c) = st.frames.get_mut(index) {
                                *c += 1;
                            }
                            last = Instant::now();
                        }
                    }
                    Ok(None) => break,
                    Err(_) => {
                        broken = true;
                        break;
                    }
                }
            }
            if broken {
                break;
            }
        }
    }
}
