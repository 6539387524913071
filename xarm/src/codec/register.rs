//! Register (command code) numbers of the private protocol (`docs/xarm-protocol.md` §3;
//! the SDK's `UxbusReg`). Only the ones the bridge and the simulated controller use are named.

/// GET_VERSION: 40-byte version string.
pub const GET_VERSION: u8 = 1;
/// GET_ROBOT_SN: 40-byte arm and control-box serial numbers.
pub const GET_ROBOT_SN: u8 = 2;
/// MOTION_EN: u8 joint (8 = all), u8 enable.
pub const MOTION_EN: u8 = 11;
/// SET_STATE: u8 state (0 run, 3 pause, 4 stop, 6 decelerated stop).
pub const SET_STATE: u8 = 12;
/// GET_STATE: u8 state.
pub const GET_STATE: u8 = 13;
/// GET_CMDNUM: u16 BE queue length.
pub const GET_CMDNUM: u8 = 14;
/// GET_ERROR: u8 error, u8 warning.
pub const GET_ERROR: u8 = 15;
/// CLEAN_ERR: clear the error code.
pub const CLEAN_ERR: u8 = 16;
/// CLEAN_WAR: clear the warning code.
pub const CLEAN_WAR: u8 = 17;
/// SET_BRAKE: u8 joint (8 = all), u8 on/off.
pub const SET_BRAKE: u8 = 18;
/// SET_MODE: u8 mode [+ u8 detection parameter].
pub const SET_MODE: u8 = 19;
/// MOVE_LINE (`set_position`): legacy f32×9 or common f32×10 + 3 (4) bytes.
pub const MOVE_LINE: u8 = 21;
/// MOVE_LINEB: line with blend radius, f32×10.
pub const MOVE_LINEB: u8 = 22;
/// MOVE_JOINT (`set_servo_angle`): f32×10 [+ u8 only-check].
pub const MOVE_JOINT: u8 = 23;
/// MOVE_JOINTB: joint move with radius, f32×10.
pub const MOVE_JOINTB: u8 = 24;
/// MOVE_HOME (`move_gohome`): f32×3 speed, acc, time.
pub const MOVE_HOME: u8 = 25;
/// SLEEP_INSTT: queued pause, f32 seconds.
pub const SLEEP_INSTT: u8 = 26;
/// MOVE_LINE_TOOL: relative line in the tool frame, f32×9.
pub const MOVE_LINE_TOOL: u8 = 28;
/// MOVE_SERVOJ (`set_servo_angle_j`, mode 1): f32×10.
pub const MOVE_SERVOJ: u8 = 29;
/// MOVE_SERVO_CART (`set_servo_cartesian`, mode 1): f32×9, the 9th is the tool-frame flag.
pub const MOVE_SERVO_CART: u8 = 30;
/// SET_TCP_OFFSET: f32×6 (mm, rad).
pub const SET_TCP_OFFSET: u8 = 35;
/// SET_LOAD_PARAM: f32×4 (kg, centre of gravity mm).
pub const SET_LOAD_PARAM: u8 = 36;
/// SET_COLLIS_SENS: u8 0–5.
pub const SET_COLLIS_SENS: u8 = 37;
/// SET_TEACH_SENS: u8 0–5.
pub const SET_TEACH_SENS: u8 = 38;
/// GET_TCP_POSE (`get_position`): f32×6.
pub const GET_TCP_POSE: u8 = 41;
/// GET_JOINT_POS (`get_servo_angle`): f32×7 [with a num byte: positions, velocities, efforts].
pub const GET_JOINT_POS: u8 = 42;
/// GET_IK: f32×6 pose → f32×7 joints.
pub const GET_IK: u8 = 43;
/// GET_FK: f32×7 joints → f32×6 pose.
pub const GET_FK: u8 = 44;
/// IS_JOINT_LIMIT: f32×7 → u8.
pub const IS_JOINT_LIMIT: u8 = 45;
/// IS_TCP_LIMIT: f32×6 → u8.
pub const IS_TCP_LIMIT: u8 = 46;
/// GET_DH: f32×28 (offset, d, alpha, a per joint).
pub const GET_DH: u8 = 67;
/// MOVE_RELATIVE: f32×11 + u8 is_joint + u8 is_axis_angle [+ only-check, motion type].
pub const MOVE_RELATIVE: u8 = 83;
/// GET_TCP_POSE_AA: f32×6 with an axis-angle orientation.
pub const GET_TCP_POSE_AA: u8 = 91;
/// RS485_RTU: u8 host id + a Modbus-RTU PDU without CRC (the gripper tunnel).
pub const RS485_RTU: u8 = 124;
/// TGPIO_W16B: u8 bid, u16 BE addr, f32 LE value — write a tool-board register.
pub const TGPIO_W16B: u8 = 127;
/// TGPIO_R16B: u8 bid, u16 BE addr → i32 BE — read a tool-board register.
pub const TGPIO_R16B: u8 = 128;
/// FEEDBACK_CHECK: no parameters.
pub const FEEDBACK_CHECK: u8 = 253;
/// SET_FEEDBACK_TYPE: u8 bitmask of `FEEDBACK_*` types.
pub const SET_FEEDBACK_TYPE: u8 = 254;

/// The SDK's name for a register we name here, if any.
pub fn name(register: u8) -> Option<&'static str> {
    Some(match register {
        GET_VERSION => "GET_VERSION",
        GET_ROBOT_SN => "GET_ROBOT_SN",
        MOTION_EN => "MOTION_EN",
        SET_STATE => "SET_STATE",
        GET_STATE => "GET_STATE",
        GET_CMDNUM => "GET_CMDNUM",
        GET_ERROR => "GET_ERROR",
        CLEAN_ERR => "CLEAN_ERR",
        CLEAN_WAR => "CLEAN_WAR",
        SET_BRAKE => "SET_BRAKE",
        SET_MODE => "SET_MODE",
        MOVE_LINE => "MOVE_LINE",
        MOVE_LINEB => "MOVE_LINEB",
        MOVE_JOINT => "MOVE_JOINT",
        MOVE_JOINTB => "MOVE_JOINTB",
        MOVE_HOME => "MOVE_HOME",
        SLEEP_INSTT => "SLEEP_INSTT",
        MOVE_LINE_TOOL => "MOVE_LINE_TOOL",
        MOVE_SERVOJ => "MOVE_SERVOJ",
        MOVE_SERVO_CART => "MOVE_SERVO_CART",
        SET_TCP_OFFSET => "SET_TCP_OFFSET",
        SET_LOAD_PARAM => "SET_LOAD_PARAM",
        SET_COLLIS_SENS => "SET_COLLIS_SENS",
        SET_TEACH_SENS => "SET_TEACH_SENS",
        GET_TCP_POSE => "GET_TCP_POSE",
        GET_JOINT_POS => "GET_JOINT_POS",
        GET_IK => "GET_IK",
        GET_FK => "GET_FK",
        IS_JOINT_LIMIT => "IS_JOINT_LIMIT",
        IS_TCP_LIMIT => "IS_TCP_LIMIT",
        GET_DH => "GET_DH",
        MOVE_RELATIVE => "MOVE_RELATIVE",
        GET_TCP_POSE_AA => "GET_TCP_POSE_AA",
        RS485_RTU => "RS485_RTU",
        TGPIO_W16B => "TGPIO_W16B",
        TGPIO_R16B => "TGPIO_R16B",
        FEEDBACK_CHECK => "FEEDBACK_CHECK",
        SET_FEEDBACK_TYPE => "SET_FEEDBACK_TYPE",
        _ => return None,
    })
}

/// Whether a register is a motion command (the SDK treats its status bits more strictly, and the
/// controller answers it with "not ready" when it cannot move).
pub fn is_motion(register: u8) -> bool {
    matches!(
        register,
        MOVE_LINE
            | MOVE_LINEB
            | MOVE_JOINT
            | MOVE_JOINTB
            | MOVE_HOME
            | SLEEP_INSTT
            | MOVE_LINE_TOOL
            | MOVE_SERVOJ
            | MOVE_SERVO_CART
            | MOVE_RELATIVE
    )
}
