//! Control-socket framing (port 502): requests, responses, motion feedback, and a reassembly
//! buffer for partial or coalesced TCP reads (`docs/xarm-protocol.md` §2).
//!
//! Every frame is `tid: u16 BE, protocol: u16 BE, length: u16 BE` followed by `length` bytes. A
//! request carries `register, params…`; a response `register, status, data…`. Parameter floats are
//! little-endian (see [`super::wire`]).

use crate::error::{Result, XarmError};

/// Bytes before the body: transaction id, protocol id, length.
pub const HEADER_LEN: usize = 6;

/// The largest body (the bytes the length field counts) we accept or produce. The SDK's receive
/// buffer is 1024 bytes and no register we know needs more than a few hundred.
pub const MAX_BODY_LEN: usize = 1024;

/// Protocol id 0: standard Modbus TCP (byte 6 is the unit id, then a Modbus PDU).
pub const PROTOCOL_MODBUS: u16 = 0;
/// Protocol id 1: the SDK's optional heartbeat frame `00 00 00 01 00 02 00 00`.
pub const PROTOCOL_HEARTBEAT: u16 = 1;
/// Protocol id 2: the private protocol (used for the handshake).
pub const PROTOCOL_PRIVATE: u16 = 2;
/// Protocol id 3: the private protocol with heartbeat (the SDK switches to it after connect).
pub const PROTOCOL_PRIVATE_HEARTBEAT: u16 = 3;

/// The register byte of an unsolicited motion-feedback frame.
pub const FEEDBACK_REGISTER: u8 = 0xFF;

/// The status byte of a response (§2.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Status(pub u8);

impl Status {
    /// Bit 3: the result is invalid or execution failed.
    pub const INVALID: u8 = 0x08;
    /// Bit 4: the controller cannot move (state 4 or 5).
    pub const NOT_READY: u8 = 0x10;
    /// Bit 5: a warning is present.
    pub const WARN: u8 = 0x20;
    /// Bit 6: an error is present.
    pub const ERROR: u8 = 0x40;

    /// The status the controller reports for its state and codes.
    pub fn from_parts(not_ready: bool, warn: bool, error: bool) -> Status {
        let mut s = 0;
        if not_ready {
            s |= Self::NOT_READY;
        }
        if warn {
            s |= Self::WARN;
        }
        if error {
            s |= Self::ERROR;
        }
        Status(s)
    }

    /// This status with the invalid bit set.
    pub fn with_invalid(self) -> Status {
        Status(self.0 | Self::INVALID)
    }

    /// Whether bit 3 (invalid / failed) is set.
    pub fn invalid(self) -> bool {
        self.0 & Self::INVALID != 0
    }

    /// Whether bit 4 (not ready) is set.
    pub fn not_ready(self) -> bool {
        self.0 & Self::NOT_READY != 0
    }

    /// Whether bit 5 (warning) is set.
    pub fn warn(self) -> bool {
        self.0 & Self::WARN != 0
    }

    /// Whether bit 6 (error) is set.
    pub fn error(self) -> bool {
        self.0 & Self::ERROR != 0
    }
}

fn header(tid: u16, protocol: u16, body_len: usize) -> Result<Vec<u8>> {
    if body_len > MAX_BODY_LEN {
        return Err(XarmError::Oversized { len: body_len, max: MAX_BODY_LEN });
    }
    let mut out = Vec::with_capacity(HEADER_LEN + body_len);
    out.extend_from_slice(&tid.to_be_bytes());
    out.extend_from_slice(&protocol.to_be_bytes());
    out.extend_from_slice(&(body_len as u16).to_be_bytes());
    Ok(out)
}

/// Validates the header at the start of `buf` and returns the whole frame's length, or `None`
/// when fewer than [`HEADER_LEN`] bytes are there. Errors for an unknown protocol id (> 3), a zero
/// length, or a length above [`MAX_BODY_LEN`]; the frame itself may still be incomplete.
pub fn frame_len(buf: &[u8]) -> Result<Option<usize>> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let protocol = u16::from_be_bytes([buf[2], buf[3]]);
    let len = usize::from(u16::from_be_bytes([buf[4], buf[5]]));
    if protocol > PROTOCOL_PRIVATE_HEARTBEAT {
        return Err(XarmError::malformed(format!("unknown protocol id {protocol}")));
    }
    if len == 0 {
        return Err(XarmError::malformed("length field 0 (no register byte)"));
    }
    if len > MAX_BODY_LEN {
        return Err(XarmError::Oversized { len, max: MAX_BODY_LEN });
    }
    Ok(Some(HEADER_LEN + len))
}

/// Checks that `frame` is exactly one complete frame and returns `(tid, protocol, body)`.
fn split(frame: &[u8]) -> Result<(u16, u16, &[u8])> {
    let Some(total) = frame_len(frame)? else {
        return Err(XarmError::short("frame header", HEADER_LEN, frame.len()));
    };
    if frame.len() < total {
        return Err(XarmError::short("frame body", total, frame.len()));
    }
    if frame.len() > total {
        return Err(XarmError::malformed(format!(
            "{} trailing bytes after a {total}-byte frame",
            frame.len() - total
        )));
    }
    let tid = u16::from_be_bytes([frame[0], frame[1]]);
    let protocol = u16::from_be_bytes([frame[2], frame[3]]);
    Ok((tid, protocol, &frame[HEADER_LEN..]))
}

/// A client→controller frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Request {
    /// Transaction id (the SDK counts 1, 2, … wrapping 65535→1).
    pub tid: u16,
    /// Protocol id (2 or 3 for the private protocol).
    pub protocol: u16,
    /// Register (command code). For protocol 0 this byte is the Modbus unit id.
    pub register: u8,
    /// Parameters.
    pub params: Vec<u8>,
}

impl Request {
    /// A request.
    pub fn new(tid: u16, protocol: u16, register: u8, params: Vec<u8>) -> Request {
        Request { tid, protocol, register, params }
    }

    /// The frame bytes; errors when the parameters exceed [`MAX_BODY_LEN`] − 1.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let mut out = header(self.tid, self.protocol, 1 + self.params.len())?;
        out.push(self.register);
        out.extend_from_slice(&self.params);
        Ok(out)
    }

    /// Parses exactly one frame.
    pub fn decode(frame: &[u8]) -> Result<Request> {
        let (tid, protocol, body) = split(frame)?;
        Ok(Request { tid, protocol, register: body[0], params: body[1..].to_vec() })
    }
}

/// A controller→client answer to a [`Request`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Response {
    /// The request's transaction id.
    pub tid: u16,
    /// The request's protocol id.
    pub protocol: u16,
    /// The request's register.
    pub register: u8,
    /// Status bits.
    pub status: Status,
    /// Reply data (empty for "status-only" replies).
    pub data: Vec<u8>,
}

impl Response {
    /// The reply to `req` with `status` and `data`.
    pub fn to(req: &Request, status: Status, data: Vec<u8>) -> Response {
        Response { tid: req.tid, protocol: req.protocol, register: req.register, status, data }
    }

    /// The frame bytes; errors when the data exceed [`MAX_BODY_LEN`] − 2.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let mut out = header(self.tid, self.protocol, 2 + self.data.len())?;
        out.push(self.register);
        out.push(self.status.0);
        out.extend_from_slice(&self.data);
        Ok(out)
    }

    /// Parses exactly one frame (which must carry at least the register and status bytes).
    pub fn decode(frame: &[u8]) -> Result<Response> {
        let (tid, protocol, body) = split(frame)?;
        if body.len() < 2 {
            return Err(XarmError::short("response register + status", 2, body.len()));
        }
        Ok(Response { tid, protocol, register: body[0], status: Status(body[1]), data: body[2..].to_vec() })
    }
}

/// Feedback type bit: motion started.
pub const FEEDBACK_MOTION_START: u8 = 1;
/// Feedback type bit: motion finished (or was discarded).
pub const FEEDBACK_MOTION_FINISH: u8 = 2;
/// Feedback type bit: a non-motion command was triggered.
pub const FEEDBACK_TRIGGER: u8 = 4;
/// Feedback type bit: another kind of command started.
pub const FEEDBACK_OTHER_START: u8 = 32;
/// Feedback type bit: another kind of command finished.
pub const FEEDBACK_OTHER_FINISH: u8 = 64;

/// Length field of a feedback frame (21 bytes in all).
const FEEDBACK_BODY_LEN: usize = 15;

/// An unsolicited motion-feedback frame (register 0xFF, §2.4), 21 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Feedback {
    /// Transaction id of the motion command it belongs to.
    pub tid: u16,
    /// Protocol id of that command.
    pub protocol: u16,
    /// The status byte (undocumented; we send the controller status).
    pub status: Status,
    /// Feedback type (one of the `FEEDBACK_*` bits).
    pub kind: u8,
    /// Register of the originating command.
    pub register: u8,
    /// Task id.
    pub task_id: u16,
    /// 0 ok, 1 failure, 2 discarded.
    pub code: u8,
    /// Controller timestamp, microseconds.
    pub timestamp_us: u64,
}

impl Feedback {
    /// The frame bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + FEEDBACK_BODY_LEN);
        out.extend_from_slice(&self.tid.to_be_bytes());
        out.extend_from_slice(&self.protocol.to_be_bytes());
        out.extend_from_slice(&(FEEDBACK_BODY_LEN as u16).to_be_bytes());
        out.push(FEEDBACK_REGISTER);
        out.push(self.status.0);
        out.push(self.kind);
        out.push(self.register);
        out.extend_from_slice(&self.task_id.to_be_bytes());
        out.push(self.code);
        out.extend_from_slice(&self.timestamp_us.to_be_bytes());
        out
    }

    /// Parses exactly one feedback frame.
    pub fn decode(frame: &[u8]) -> Result<Feedback> {
        let (tid, protocol, b) = split(frame)?;
        if b[0] != FEEDBACK_REGISTER {
            return Err(XarmError::malformed(format!("register {} is not a feedback frame", b[0])));
        }
        if b.len() < FEEDBACK_BODY_LEN {
            return Err(XarmError::short("feedback frame", HEADER_LEN + FEEDBACK_BODY_LEN, frame.len()));
        }
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&b[7..15]);
        Ok(Feedback {
            tid,
            protocol,
            status: Status(b[1]),
            kind: b[2],
            register: b[3],
            task_id: u16::from_be_bytes([b[4], b[5]]),
            code: b[6],
            timestamp_us: u64::from_be_bytes(ts),
        })
    }
}

/// What a client reads from the control socket.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ServerFrame {
    /// An answer to a request.
    Response(Response),
    /// Unsolicited motion feedback.
    Feedback(Feedback),
}

impl ServerFrame {
    /// Parses exactly one controller→client frame.
    pub fn decode(frame: &[u8]) -> Result<ServerFrame> {
        if frame.len() > HEADER_LEN && frame[HEADER_LEN] == FEEDBACK_REGISTER {
            Feedback::decode(frame).map(ServerFrame::Feedback)
        } else {
            Response::decode(frame).map(ServerFrame::Response)
        }
    }
}

/// Reassembles frames from a byte stream (partial and coalesced reads).
///
/// After an error the stream cannot be resynchronised (the protocol has no delimiter): drop the
/// connection.
#[derive(Debug, Default)]
pub struct FrameBuffer {
    buf: Vec<u8>,
}

impl FrameBuffer {
    /// An empty buffer.
    pub fn new() -> FrameBuffer {
        FrameBuffer::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes buffered but not yet returned as frames.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Drops everything buffered.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// The next complete frame, `None` when more bytes are needed, or an error for a bad header.
    pub fn next_frame(&mut self) -> Result<Option<Vec<u8>>> {
        match frame_len(&self.buf)? {
            Some(n) if self.buf.len() >= n => Ok(Some(self.buf.drain(..n).collect())),
            _ => Ok(None),
        }
    }
}
