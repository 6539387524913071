//! Codec tests: a round trip per register, the reference hex traces, framing errors.

use crate::codec::frame::{self, FEEDBACK_MOTION_FINISH, HEADER_LEN, MAX_BODY_LEN, frame_len};
use crate::codec::modbus::{self as mb, RtuRequest, RtuResponse};
use crate::codec::reply::{self, JointStates, RobotSn, VersionInfo};
use crate::codec::report::{self, NormalFields, Report, ReportBuffer, ReportHeader, ReportKind, RichFields};
use crate::codec::{
    Command, Feedback, FrameBuffer, LineFlags, MoveJoint, MoveLine, Request, Response, ServerFrame, Status,
    register as reg,
};
use crate::error::XarmError;

/// One command of every typed register (and two untyped ones).
pub(super) fn sample_commands() -> Vec<Command> {
    use Command as C;
    let inf = f32::INFINITY;
    vec![
        C::GetVersion,
        C::GetRobotSn,
        C::MotionEnable { joint: 8, enable: true },
        C::MotionEnable { joint: 3, enable: false },
        C::SetState(0),
        C::SetState(4),
        C::GetState,
        C::GetCmdNum,
        C::GetError,
        C::CleanError,
        C::CleanWarn,
        C::SetBrake { joint: 8, on: true },
        C::SetMode { mode: 1, detection: Some(0) },
        C::SetMode { mode: 7, detection: None },
        C::MoveLine(MoveLine::new([300.0, -20.5, 250.0, 3.0, 0.0, inf], 100.0, 2000.0)),
        C::MoveLine(MoveLine {
            pose: [1.0, 2.0, 3.0, 0.1, 0.2, 0.3],
            speed: 50.0,
            acc: 500.0,
            mvtime: 0.0,
            radius: Some(5.0),
            flags: Some(LineFlags {
                tool_coord: true,
                axis_angle: true,
                only_check: 1,
                motion_type: Some(2),
            }),
        }),
        C::MoveLine(MoveLine {
            pose: [1.0, 2.0, 3.0, 0.1, 0.2, 0.3],
            speed: 50.0,
            acc: 500.0,
            mvtime: 0.0,
            radius: None,
            flags: None,
        }),
        C::MoveJoint(MoveJoint::new([0.1, -0.2, 0.3, 1.0, inf, 1.2, -0.5], 0.35, 8.7)),
        C::MoveJoint(MoveJoint {
            joints: [0.0; 7],
            speed: 1.0,
            acc: 2.0,
            mvtime: 0.0,
            radius: Some(10.0),
            only_check: Some(1),
        }),
        C::MoveHome { speed: 0.35, acc: 8.7, mvtime: 0.0 },
        C::Sleep(1.5),
        C::ServoJ { joints: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7], speed: 0.0, acc: 0.0, mvtime: 0.0 },
        C::ServoCartesian {
            pose: [400.0, 0.0, 300.0, 3.0, 0.0, 0.0],
            speed: 200.0,
            acc: 2000.0,
            tool_coord: 1.0,
        },
        C::SetTcpOffset([0.0, 0.0, 172.0, 0.0, 0.0, 0.0]),
        C::SetLoad([0.82, 0.0, 0.0, 48.0]),
        C::SetCollisionSensitivity(3),
        C::SetTeachSensitivity(5),
        C::GetTcpPose,
        C::GetJointPos { num: None },
        C::GetJointPos { num: Some(3) },
        C::GetIk { pose: [400.0, 0.0, 300.0, 3.0, 0.0, 0.0], extra: vec![1] },
        C::GetFk([0.0; 7]),
        C::IsJointLimit([0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        C::IsTcpLimit([800.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        C::GetDh,
        C::Rs485Rtu { host: 9, pdu: vec![8, 3, 7, 2, 0, 2] },
        C::TgpioWrite16 { bid: 9, addr: 0x1A0B, value: 11.0, sync: None },
        C::TgpioWrite16 { bid: 9, addr: 0x0607, value: 1.0, sync: Some(1) },
        C::TgpioRead16 { bid: 9, addr: 0x0A0B },
        C::FeedbackCheck,
        C::SetFeedbackType(2),
        C::Other { register: 31, params: vec![0, 0, 0x7A, 0x44] },
        C::Other { register: 200, params: vec![] },
    ]
}

#[test]
fn every_register_round_trips() {
    for (i, cmd) in sample_commands().into_iter().enumerate() {
        for protocol in [frame::PROTOCOL_PRIVATE, frame::PROTOCOL_PRIVATE_HEARTBEAT] {
            let tid = 1 + i as u16 * 997;
            let bytes = cmd.to_request(tid, protocol).encode().expect("encodable");
            assert_eq!(frame_len(&bytes).unwrap(), Some(bytes.len()));
            let req = Request::decode(&bytes).expect("decodes");
            assert_eq!((req.tid, req.protocol, req.register), (tid, protocol, cmd.register()));
            let back = Command::from_request(&req).unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
            // Compare bytes (the samples hold +inf, which compares fine, but be exact).
            assert_eq!(back.encode_params(), cmd.encode_params(), "{cmd:?}");
            assert_eq!(back, cmd);
        }
    }
}

#[test]
fn request_and_response_bytes_match_the_protocol() {
    // GET_VERSION, tid 1, protocol 2: 00 01 | 00 02 | 00 01 | 01.
    let r = Command::GetVersion.to_request(1, 2).encode().unwrap();
    assert_eq!(r, [0, 1, 0, 2, 0, 1, 1]);
    // SET_MODE 1 with detection 0, protocol 3.
    let r = Command::SetMode { mode: 1, detection: Some(0) }.to_request(0x1234, 3).encode().unwrap();
    assert_eq!(r, [0x12, 0x34, 0, 3, 0, 3, 19, 1, 0]);
    // Floats are little-endian: +inf is 00 00 80 7F; 11.0 is 00 00 30 41.
    let p = Command::TgpioWrite16 { bid: 9, addr: 0x1A0B, value: 11.0, sync: None }.encode_params();
    assert_eq!(p, [9, 0x1A, 0x0B, 0x00, 0x00, 0x30, 0x41]);
    let line = Command::MoveLine(MoveLine::new([f32::INFINITY; 6], 100.0, 2000.0)).encode_params();
    assert_eq!(&line[..4], &[0, 0, 0x80, 0x7F]);
    assert_eq!(line.len(), 43);
    // A GET_STATE reply: register 13, status 0x10, data [4].
    let req = Request::new(7, 3, reg::GET_STATE, vec![]);
    let resp = Response::to(&req, Status(Status::NOT_READY), vec![4]);
    let bytes = resp.encode().unwrap();
    assert_eq!(bytes, [0, 7, 0, 3, 0, 3, 13, 0x10, 4]);
    assert_eq!(Response::decode(&bytes).unwrap(), resp);
    assert!(resp.status.not_ready() && !resp.status.error() && !resp.status.warn() && !resp.status.invalid());
    let s = Status::from_parts(true, true, true).with_invalid();
    assert_eq!(s.0, 0x78);
}

#[test]
fn gripper_traces_of_the_reference_encode_and_decode() {
    // §3.6 traces: request params after register 0x7C, and reply data after the status byte.
    let cases: [(RtuRequest, &[u8], &[u8]); 5] = [
        (
            RtuRequest::WriteMultiple { slave: 8, addr: 0x0101, values: vec![0] },
            &[9, 8, 0x10, 1, 1, 0, 1, 2, 0, 0],
            &[9, 8, 0x10, 1, 1, 0, 1],
        ),
        (
            RtuRequest::ReadHolding { slave: 8, addr: 0x000F, count: 1 },
            &[9, 8, 3, 0, 0x0F, 0, 1],
            &[9, 8, 3, 2, 0, 0],
        ),
        (
            RtuRequest::WriteMultiple { slave: 8, addr: 0x0303, values: vec![5000] },
            &[9, 8, 0x10, 3, 3, 0, 1, 2, 0x13, 0x88],
            &[9, 8, 0x10, 3, 3, 0, 1],
        ),
        (
            RtuRequest::WriteMultiple { slave: 8, addr: 0x0700, values: mb::i32_to_regs(400).to_vec() },
            &[9, 8, 0x10, 7, 0, 0, 2, 4, 0, 0, 1, 0x90],
            &[9, 8, 0x10, 7, 0, 0, 2],
        ),
        (
            RtuRequest::ReadHolding { slave: 8, addr: 0x0702, count: 2 },
            &[9, 8, 3, 7, 2, 0, 2],
            &[9, 8, 3, 4, 0, 0, 1, 0x90],
        ),
    ];
    for (req, params, reply_data) in cases {
        let cmd = Command::Rs485Rtu { host: 9, pdu: req.encode() };
        assert_eq!(cmd.encode_params(), params, "{req:?}");
        let Command::Rs485Rtu { pdu, .. } = Command::decode(reg::RS485_RTU, params).unwrap() else {
            panic!()
        };
        assert_eq!(RtuRequest::decode(&pdu).unwrap(), Ok(req.clone()));
        let (host, rtu) = reply::decode_rs485(reply_data).unwrap();
        assert_eq!(host, 9);
        let resp = RtuResponse::decode(&rtu).unwrap();
        assert_eq!(reply::encode_rs485(9, &resp.encode()), reply_data);
    }
    let pos = RtuResponse::decode(&[8, 3, 4, 0, 0, 1, 0x90]).unwrap();
    assert_eq!(pos, RtuResponse::ReadHolding { slave: 8, values: vec![0, 400] });
    assert_eq!(mb::regs_to_i32(0, 400), 400);
    assert_eq!(mb::regs_to_i32(0xFFFF, 0xFFF6), -10);
    // The baud probe: register 0x80 with 09 0a 0b -> 00 00 00 0b.
    assert_eq!(Command::TgpioRead16 { bid: 9, addr: 0x0A0B }.encode_params(), [9, 0x0A, 0x0B]);
    assert_eq!(reply::encode_tgpio_value(11), [0, 0, 0, 0x0B]);
    assert_eq!(reply::decode_tgpio_value(&[0, 0, 0, 0x0B]).unwrap(), 11);
    // Exceptions and unsupported functions.
    let ex = RtuResponse::Exception { slave: 8, function: 3, code: 2 };
    assert_eq!(ex.encode(), [8, 0x83, 2]);
    assert_eq!(RtuResponse::decode(&[8, 0x83, 2]).unwrap(), ex);
    assert_eq!(RtuRequest::decode(&[8, 0x2B, 0, 0]).unwrap(), Err(0x2B));
    assert_eq!(
        RtuRequest::decode(&RtuRequest::WriteSingle { slave: 8, addr: 0x100, value: 1 }.encode()).unwrap(),
        Ok(RtuRequest::WriteSingle { slave: 8, addr: 0x100, value: 1 })
    );
    assert!(RtuRequest::decode(&[8, 0x10, 7, 0, 0, 2, 3, 0, 0, 1]).is_err(), "byte count must be 2 x count");
    assert!(RtuRequest::decode(&[8, 3, 0, 0, 0, 0]).is_err(), "zero registers");
    assert!(RtuResponse::decode(&[8, 3, 3, 0, 0, 1]).is_err(), "odd byte count");
}

#[test]
fn replies_round_trip() {
    let v = VersionInfo::simulated();
    assert_eq!(v.to_string(), "7,7,XS1304,AC1303,v2.5.5");
    let data = v.encode();
    assert_eq!(data.len(), reply::STRING_LEN);
    assert_eq!(VersionInfo::decode(&data).unwrap(), v);
    assert!(v.firmware_at_least(2, 4, 101) && !v.firmware_at_least(2, 5, 6));
    let doc = VersionInfo::parse("6,6,XI1202,AC1302,v1.12.10").unwrap();
    assert_eq!((doc.axis, doc.device_type, doc.firmware), (6, 6, (1, 12, 10)));
    assert!(VersionInfo::parse("7,7,XS1304").is_err());
    assert!(VersionInfo::parse("x,7,a,b,v1.2.3").is_err());
    assert!(VersionInfo::parse("7,7,a,b,v1.2").is_err());

    let sn = RobotSn { arm: "XI120204201B02".into(), control_box: "AC130202B02L02".into() };
    assert_eq!(RobotSn::decode(&sn.encode()).unwrap(), sn);
    let mut doc = b"XI120204201B02\0AC130202B02L02\n".to_vec();
    doc.resize(40, b'\n');
    assert_eq!(RobotSn::decode(&doc).unwrap(), sn);

    assert_eq!(reply::decode_cmdnum(&reply::encode_cmdnum(513)).unwrap(), 513);
    assert_eq!(reply::encode_cmdnum(513), [2, 1], "u16 counts are big-endian");
    assert_eq!(reply::decode_error_warn(&reply::encode_error_warn(23, 14)).unwrap(), (23, 14));
    let pose = [206.0, 0.0, 120.5, std::f32::consts::PI, 0.0, 0.0];
    assert_eq!(reply::decode_f32s::<6>(&reply::encode_f32s(&pose), "pose").unwrap(), pose);
    let js = JointStates { positions: [0.1; 7], velocities: [0.2; 7], efforts: [0.3; 7] };
    assert_eq!(js.encode(3).len(), 84);
    assert_eq!(JointStates::decode(&js.encode(3)).unwrap(), js);
    let only = JointStates::decode(&js.encode(1)).unwrap();
    assert_eq!((only.positions, only.velocities), (js.positions, [0.0; 7]));
    assert!(matches!(reply::decode_f32s::<7>(&[0; 27], "joints"), Err(XarmError::Short { .. })));
    assert!(reply::decode_error_warn(&[1]).is_err());
    assert!(reply::decode_rs485(&[]).is_err());
}

#[test]
fn feedback_frames_round_trip_and_are_told_apart() {
    let fb = Feedback {
        tid: 42,
        protocol: 3,
        status: Status(0),
        kind: FEEDBACK_MOTION_FINISH,
        register: reg::MOVE_LINE,
        task_id: 7,
        code: 0,
        timestamp_us: 123_456_789,
    };
    let bytes = fb.encode();
    assert_eq!(bytes.len(), 21);
    assert_eq!(u16::from_be_bytes([bytes[4], bytes[5]]), 15);
    assert_eq!(ServerFrame::decode(&bytes).unwrap(), ServerFrame::Feedback(fb));
    let resp = Response::to(&Request::new(42, 3, reg::MOVE_LINE, vec![]), Status(0), vec![]);
    assert_eq!(ServerFrame::decode(&resp.encode().unwrap()).unwrap(), ServerFrame::Response(resp));
    assert!(Feedback::decode(&bytes[..20]).is_err());
}

fn sample_reports() -> Vec<Report> {
    let header = ReportHeader {
        state: 2,
        mode: 1,
        cmd_num: 3,
        joints: [0.1, -0.2, 0.3, 1.0, 0.0, 1.2, -0.4],
        pose: [400.0, 10.0, 300.0, 3.1, 0.05, -0.2],
        torques: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
    };
    let normal = NormalFields { brake: 0xFF, enable: 0xFF, error: 23, warn: 14, ..NormalFields::default() };
    let rich = RichFields {
        version: "v2.5.5".into(),
        tcp_limits: [1e5, 1.0, 5e4, 0.1, 1000.0],
        temperatures: [30, 31, 32, 33, 34, 35, -5],
        counter: 99,
        joint_speeds: [0.5; 7],
        axis_angle: [3.1, 0.0, 0.0],
        ..RichFields::default()
    };
    vec![
        Report { kind: ReportKind::Real, header, normal: None, rich: None, ft: None },
        Report { kind: ReportKind::Real, header, normal: None, rich: None, ft: Some([[1.0; 6], [2.0; 6]]) },
        Report { kind: ReportKind::Normal, header, normal: Some(normal), rich: None, ft: None },
        Report { kind: ReportKind::Rich, header, normal: Some(normal), rich: Some(rich), ft: None },
    ]
}

#[test]
fn reports_round_trip_with_the_documented_lengths() {
    for (r, len) in sample_reports().into_iter().zip([87, 135, 145, 587]) {
        let bytes = r.encode();
        assert_eq!(bytes.len(), len);
        assert_ne!(bytes.len(), 233, "never announce 233 (an SDK quirk)");
        assert_eq!(u32::from_be_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize, len);
        assert_eq!(bytes[4], 2 | (1 << 4), "state | mode << 4");
        assert_eq!(Report::decode(r.kind, &bytes).unwrap(), r);
        if r.kind == ReportKind::Rich {
            assert_eq!(bytes[314], 0, "is_simulation_robot must stay 0");
            assert_eq!((bytes[145], bytes[146], bytes[147], bytes[148]), (7, 7, 0xAA, 0x55));
        }
    }
    // An older firmware's 245-byte rich frame still decodes.
    let rich = &sample_reports()[3];
    let mut short = rich.encode()[..report::RICH_MIN_LEN].to_vec();
    short[0..4].copy_from_slice(&(report::RICH_MIN_LEN as u32).to_be_bytes());
    let r = Report::decode(ReportKind::Rich, &short).unwrap();
    assert_eq!(r.header, rich.header);
    assert_eq!(r.rich.unwrap().counter, 0);
}

#[test]
fn bad_reports_are_errors() {
    let normal = sample_reports()[2].encode();
    let mut b = normal.clone();
    b[4] = 0x0C; // state 12
    assert!(matches!(Report::decode(ReportKind::Normal, &b), Err(XarmError::Malformed(_))));
    let mut b = normal.clone();
    b[131] = 9; // collision sensitivity 9
    assert!(Report::decode(ReportKind::Normal, &b).is_err());
    assert!(Report::decode(ReportKind::Normal, &normal[..144]).is_err(), "length field mismatch");
    let real = sample_reports()[0].encode();
    assert!(matches!(Report::decode(ReportKind::Normal, &real), Err(XarmError::Short { .. })));
    assert!(Report::decode(ReportKind::Real, &[0, 0]).is_err());

    let mut buf = ReportBuffer::new();
    buf.push(&normal[..100]);
    assert_eq!(buf.next_frame().unwrap(), None);
    buf.push(&normal[100..]);
    buf.push(&real);
    assert_eq!(buf.next_frame().unwrap().unwrap(), normal);
    assert_eq!(buf.next_frame().unwrap().unwrap(), real);
    assert_eq!(buf.next_frame().unwrap(), None);
    let mut buf = ReportBuffer::new();
    buf.push(&[0, 0, 0x10, 0]);
    assert!(matches!(buf.next_frame(), Err(XarmError::Oversized { .. })));
    let mut buf = ReportBuffer::new();
    buf.push(&[0, 0, 0, 10]);
    assert!(matches!(buf.next_frame(), Err(XarmError::Malformed(_))));
}

#[test]
fn framing_errors_are_typed() {
    let good = Command::GetTcpPose.to_request(5, 2).encode().unwrap();
    // Every strict prefix is short.
    for n in 0..good.len() {
        assert!(matches!(Request::decode(&good[..n]), Err(XarmError::Short { .. })), "prefix {n}");
    }
    // Trailing bytes, protocol 4, length 0, an oversized length.
    let mut long = good.clone();
    long.push(0);
    assert!(matches!(Request::decode(&long), Err(XarmError::Malformed(_))));
    assert!(matches!(Request::decode(&[0, 1, 0, 4, 0, 1, 1]), Err(XarmError::Malformed(_))));
    assert!(matches!(Request::decode(&[0, 1, 0, 2, 0, 0]), Err(XarmError::Malformed(_))));
    let big = (MAX_BODY_LEN as u16 + 1).to_be_bytes();
    assert!(matches!(frame_len(&[0, 1, 0, 2, big[0], big[1]]), Err(XarmError::Oversized { .. })));
    assert!(Request::new(1, 2, 1, vec![0; MAX_BODY_LEN]).encode().is_err());
    assert!(Request::new(1, 2, 1, vec![0; MAX_BODY_LEN - 1]).encode().is_ok());
    // A response needs its status byte.
    assert!(matches!(Response::decode(&[0, 1, 0, 2, 0, 1, 13]), Err(XarmError::Short { .. })));
    // Known registers reject wrong parameter layouts.
    assert!(Command::decode(reg::MOVE_LINE, &[0; 5]).is_err());
    assert!(Command::decode(reg::MOVE_LINE, &[0; 41]).is_err());
    assert!(Command::decode(reg::GET_STATE, &[1]).is_err());
    assert!(Command::decode(reg::MOTION_EN, &[8]).is_err());
    assert!(Command::decode(reg::MOVE_SERVO_CART, &[0; 35]).is_err());
    assert!(Command::decode(reg::RS485_RTU, &[9]).is_err());
    // Garbage that looks like HTTP has an unknown protocol id.
    assert!(matches!(frame_len(b"GET / HTTP/1.1\r\n"), Err(XarmError::Malformed(_))));
}

#[test]
fn the_frame_buffer_reassembles_split_and_coalesced_frames() {
    let a = Command::GetVersion.to_request(1, 2).encode().unwrap();
    let b = Command::MoveLine(MoveLine::new([1.0; 6], 10.0, 100.0)).to_request(2, 3).encode().unwrap();
    let heartbeat = [0u8, 0, 0, 1, 0, 2, 0, 0];
    let stream: Vec<u8> = [a.clone(), heartbeat.to_vec(), b.clone()].concat();
    let mut fb = FrameBuffer::new();
    let mut out = Vec::new();
    for byte in &stream {
        fb.push(&[*byte]);
        while let Some(f) = fb.next_frame().unwrap() {
            out.push(f);
        }
    }
    assert_eq!(out, vec![a.clone(), heartbeat.to_vec(), b.clone()]);
    assert_eq!(fb.pending(), 0);
    let hb = Request::decode(&heartbeat).unwrap();
    assert_eq!((hb.protocol, hb.register, hb.params.as_slice()), (1, 0, &[0u8][..]));
    fb.push(&stream);
    assert_eq!(fb.next_frame().unwrap().unwrap(), a);
    fb.clear();
    assert_eq!(fb.next_frame().unwrap(), None);
    assert_eq!(HEADER_LEN, 6);
}
