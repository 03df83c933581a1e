//! LEGO NXT direct commands with the Bluetooth framing (a 2-byte
//! little-endian length, then the telegram), as pure encoders and decoders,
//! and [`SensorPoll`], the sans-io state machine that reads the HiTechnic
//! angle sensor and the tacho counts without ever reading a clock.
//!
//! The firmware behaviour these follow (LEGO's Bluetooth Developer Kit,
//! "Direct Commands", and nxt-python's `brick.py`/`sensor/digital.py`):
//! - A telegram whose type byte is 0x80 asks for no reply; the firmware just
//!   executes it. 0x00 asks for a reply `[0x02, opcode, status, …]`.
//! - After SETINPUTMODE the firmware marks the port's data invalid for about
//!   20 ms; LSWRITE is refused with status 0xE0 meanwhile, and
//!   GETINPUTVALUES answers `valid = 0` until it has settled.
//! - LSWRITE starts an I²C transaction that takes about 5 ms; LSGETSTATUS
//!   and LSREAD answer 0x20 (pending) until it is done, and LSGETSTATUS then
//!   answers the number of bytes ready.
//! - A real bus glitches now and then (status 0xDD); a read is retried.

/// Direct command, reply required.
pub const DIRECT_REPLY: u8 = 0x00;
/// Direct command, no reply (the 0x80 bit of the type byte).
pub const DIRECT_NO_REPLY: u8 = 0x80;
/// Reply telegram type.
pub const REPLY: u8 = 0x02;
/// SETOUTPUTSTATE.
pub const SET_OUTPUT_STATE: u8 = 0x04;
/// SETINPUTMODE.
pub const SET_INPUT_MODE: u8 = 0x05;
/// GETOUTPUTSTATE.
pub const GET_OUTPUT_STATE: u8 = 0x06;
/// GETINPUTVALUES.
pub const GET_INPUT_VALUES: u8 = 0x07;
/// GETBATTERYLEVEL: the brick's battery, millivolts.
pub const GET_BATTERY_LEVEL: u8 = 0x0B;
/// LSGETSTATUS.
pub const LS_GET_STATUS: u8 = 0x0E;
/// LSWRITE.
pub const LS_WRITE: u8 = 0x0F;
/// LSREAD.
pub const LS_READ: u8 = 0x10;
/// Motor mode bit: power on.
pub const MODE_ON: u8 = 0x01;
/// Motor mode bit: brake (the output is shorted between PWM pulses, never left floating).
pub const MODE_BRAKE: u8 = 0x02;
/// Motor mode bit: regulation enabled.
pub const MODE_REGULATED: u8 = 0x04;
/// Motor mode bits of a brake: MOTORON | BRAKE | REGULATED.
pub const MODE_ON_BRAKE_REGULATED: u8 = MODE_ON | MODE_BRAKE | MODE_REGULATED;
/// Regulation mode: none.
pub const REGULATION_IDLE: u8 = 0x00;
/// Regulation mode: motor speed.
pub const REGULATION_SPEED: u8 = 0x01;
/// Run state IDLE.
pub const RUN_STATE_IDLE: u8 = 0x00;
/// Run state RUNNING.
pub const RUN_STATE_RUNNING: u8 = 0x20;
/// Sensor type LOWSPEED_9V (I²C with 9 V supply).
pub const LOWSPEED_9V: u8 = 0x0B;
/// Sensor mode RAW.
pub const MODE_RAW: u8 = 0x00;
/// Status: pending communication transaction in progress.
pub const STATUS_PENDING: u8 = 0x20;
/// Status: communication bus error.
pub const STATUS_BUS_ERROR: u8 = 0xDD;
/// Status: specified channel/connection not configured or busy.
pub const STATUS_NOT_READY: u8 = 0xE0;
/// HiTechnic angle sensor's I²C address.
pub const HITECHNIC_ADDRESS: u8 = 0x02;
/// Register of the angle / 2 (then the low bit).
pub const HITECHNIC_ANGLE_REGISTER: u8 = 0x42;
/// Bytes read from the angle register.
pub const HITECHNIC_ANGLE_BYTES: u8 = 2;

/// The name of a direct-command opcode, for messages.
pub fn opcode_name(opcode: u8) -> &'static str {
    match opcode {
        SET_OUTPUT_STATE => "SETOUTPUTSTATE",
        SET_INPUT_MODE => "SETINPUTMODE",
        GET_OUTPUT_STATE => "GETOUTPUTSTATE",
        GET_INPUT_VALUES => "GETINPUTVALUES",
        GET_BATTERY_LEVEL => "GETBATTERYLEVEL",
        LS_GET_STATUS => "LSGETSTATUS",
        LS_WRITE => "LSWRITE",
        LS_READ => "LSREAD",
        _ => "opcode",
    }
}

/// What a status byte means (the Direct Commands document's table).
pub fn status_meaning(status: u8) -> &'static str {
    match status {
        0x00 => "success",
        STATUS_PENDING => "pending communication transaction in progress",
        0xBD => "request failed",
        0xBE => "unknown command opcode",
        0xBF => "insane packet",
        0xC0 => "data contains out-of-range values",
        STATUS_BUS_ERROR => "communication bus error",
        0xDE => "no free memory in communication buffer",
        0xDF => "specified channel/connection is not valid",
        STATUS_NOT_READY => "specified channel/connection not configured or busy",
        0xEC => "no active program",
        0xED => "illegal size specified",
        0xF0 => "bad input or output specified",
        0xFF => "bad arguments",
        _ => "unknown status",
    }
}

/// A reply that is not the success the caller needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReplyError {
    /// The brick answered the right opcode with an error status.
    Status {
        /// The opcode asked.
        opcode: u8,
        /// The status answered.
        status: u8,
    },
    /// Not a reply to the opcode asked, or too short to decode.
    Malformed {
        /// The opcode asked.
        opcode: u8,
        /// What is wrong.
        detail: String,
    },
}

impl ReplyError {
    /// The status byte, when the brick answered one.
    pub fn status(&self) -> Option<u8> {
        match self {
            ReplyError::Status { status, .. } => Some(*status),
            ReplyError::Malformed { .. } => None,
        }
    }
}

impl std::fmt::Display for ReplyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReplyError::Status { opcode, status } => {
                write!(f, "NXT error status 0x{status:02X} ({}) for opcode 0x{opcode:02X} ({})", status_meaning(*status), opcode_name(*opcode))
            }
            ReplyError::Malformed { opcode, detail } => write!(f, "bad NXT reply to opcode 0x{opcode:02X} ({}): {detail}", opcode_name(*opcode)),
        }
    }
}

/// Prefixes a telegram with its 2-byte little-endian length.
pub fn frame(telegram: &[u8]) -> Vec<u8> {
    let mut v = (telegram.len() as u16).to_le_bytes().to_vec();
    v.extend_from_slice(telegram);
    v
}

fn direct(reply: bool, opcode: u8, args: &[u8]) -> Vec<u8> {
    let mut t = vec![if reply { DIRECT_REPLY } else { DIRECT_NO_REPLY }, opcode];
    t.extend_from_slice(args);
    frame(&t)
}

/// The fields of SETOUTPUTSTATE that say what a motor does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutputState {
    /// Power, −100..100 %.
    pub power: i8,
    /// Mode bits ([`MODE_ON`], [`MODE_BRAKE`], [`MODE_REGULATED`]).
    pub mode: u8,
    /// Regulation mode ([`REGULATION_IDLE`], [`REGULATION_SPEED`]).
    pub regulation: u8,
    /// Run state ([`RUN_STATE_IDLE`], [`RUN_STATE_RUNNING`]).
    pub run_state: u8,
}

impl OutputState {
    /// Drives at `power` % unregulated, braked between PWM pulses
    /// (MOTORON | BRAKE), so the power sets the motor's mean voltage, which
    /// the force model needs; speed regulation would make it a speed.
    pub fn run(power: i8) -> Self {
        Self { power, mode: MODE_ON | MODE_BRAKE, regulation: REGULATION_IDLE, run_state: RUN_STATE_RUNNING }
    }

    /// Holds the motor: MOTORON | BRAKE | REGULATED, speed regulation, run
    /// state RUNNING, power 0, as nxt-python's `brake()`. The firmware then
    /// actively holds speed 0; with the motor off it would float.
    pub fn brake() -> Self {
        Self { power: 0, mode: MODE_ON_BRAKE_REGULATED, regulation: REGULATION_SPEED, run_state: RUN_STATE_RUNNING }
    }

    /// Lets the motor float (mode, regulation and run state idle), as
    /// nxt-python's `idle()`: the cart rolls on.
    pub fn coast() -> Self {
        Self { power: 0, mode: 0, regulation: REGULATION_IDLE, run_state: RUN_STATE_IDLE }
    }

    /// Whether this state brakes the motor (what [`Self::brake`] sends).
    pub fn is_brake(&self) -> bool {
        *self == Self::brake()
    }
}

/// SETOUTPUTSTATE for a port (0–2, 0xFF = all); turn ratio 0, tacho limit 0
/// (run forever). `reply` asks for a reply (0x00) or not (0x80).
pub fn set_output_state(port: u8, state: &OutputState, reply: bool) -> Vec<u8> {
    direct(reply, SET_OUTPUT_STATE, &[port, state.power as u8, state.mode, state.regulation, 0, state.run_state, 0, 0, 0, 0])
}

/// Decodes a SETOUTPUTSTATE telegram (without the length prefix): port and state.
pub fn parse_set_output_state(telegram: &[u8]) -> Option<(u8, OutputState)> {
    match telegram {
        [_, SET_OUTPUT_STATE, port, power, mode, regulation, _turn, run_state, ..] => {
            Some((*port, OutputState { power: *power as i8, mode: *mode, regulation: *regulation, run_state: *run_state }))
        }
        _ => None,
    }
}

/// GETOUTPUTSTATE for a port.
pub fn get_output_state(port: u8) -> Vec<u8> {
    direct(true, GET_OUTPUT_STATE, &[port])
}

/// SETINPUTMODE: an I²C sensor on `port` (0–3), raw mode, reply required.
pub fn set_input_lowspeed(port: u8) -> Vec<u8> {
    direct(true, SET_INPUT_MODE, &[port, LOWSPEED_9V, MODE_RAW])
}

/// GETINPUTVALUES for a port (its `valid` flag tells when SETINPUTMODE has settled).
pub fn get_input_values(port: u8) -> Vec<u8> {
    direct(true, GET_INPUT_VALUES, &[port])
}

/// LSGETSTATUS for a port.
pub fn ls_get_status(port: u8) -> Vec<u8> {
    direct(true, LS_GET_STATUS, &[port])
}

/// LSWRITE: ask the HiTechnic angle sensor for its 2 angle bytes.
pub fn ls_write_angle(port: u8) -> Vec<u8> {
    direct(true, LS_WRITE, &[port, 2, HITECHNIC_ANGLE_BYTES, HITECHNIC_ADDRESS, HITECHNIC_ANGLE_REGISTER])
}

/// LSREAD.
pub fn ls_read(port: u8) -> Vec<u8> {
    direct(true, LS_READ, &[port])
}

/// Checks a reply telegram (without the length prefix) to `opcode` and
/// returns its payload after the status byte.
pub fn check_reply(telegram: &[u8], opcode: u8) -> Result<&[u8], ReplyError> {
    match telegram {
        [REPLY, op, 0, rest @ ..] if *op == opcode => Ok(rest),
        [REPLY, op, status, ..] if *op == opcode => Err(ReplyError::Status { opcode, status: *status }),
        _ => Err(ReplyError::Malformed { opcode, detail: format!("unexpected telegram {telegram:02X?}") }),
    }
}

fn short(opcode: u8) -> ReplyError {
    ReplyError::Malformed { opcode, detail: "reply too short".into() }
}

/// GETBATTERYLEVEL, reply required.
pub fn get_battery_level() -> Vec<u8> {
    direct(true, GET_BATTERY_LEVEL, &[])
}

/// The battery's voltage, V, from a GETBATTERYLEVEL reply payload (a
/// little-endian u16 of millivolts).
pub fn battery_volts(payload: &[u8]) -> Result<f64, ReplyError> {
    let b = payload.get(0..2).ok_or_else(|| short(GET_BATTERY_LEVEL))?;
    Ok(f64::from(u16::from_le_bytes([b[0], b[1]])) / 1e3)
}

/// Rotation count (degrees) from a GETOUTPUTSTATE reply payload.
pub fn rotation_count(payload: &[u8]) -> Result<i32, ReplyError> {
    // port, power, mode, regulation, turn, run state, tacho limit (4),
    // tacho count (4), block tacho count (4), rotation count (4)
    let b = payload.get(18..22).ok_or_else(|| short(GET_OUTPUT_STATE))?;
    Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// The `valid` flag of a GETINPUTVALUES reply payload (port, valid, calibrated, …).
pub fn input_valid(payload: &[u8]) -> Result<bool, ReplyError> {
    payload.get(1).map(|v| *v != 0).ok_or_else(|| short(GET_INPUT_VALUES))
}

/// Bytes ready from an LSGETSTATUS reply payload.
pub fn ls_bytes_ready(payload: &[u8]) -> Result<u8, ReplyError> {
    payload.first().copied().ok_or_else(|| short(LS_GET_STATUS))
}

/// Angle in degrees (0–359) from an LSREAD reply payload.
pub fn hitechnic_angle_deg(payload: &[u8]) -> Result<u16, ReplyError> {
    match payload {
        [n, a, b, ..] if *n >= 2 => Ok(2 * *a as u16 + (*b & 1) as u16),
        _ => Err(ReplyError::Malformed { opcode: LS_READ, detail: "fewer than 2 bytes read".into() }),
    }
}

/// Consecutive failed reads after which a sensor is declared lost. Five
/// attempts take ~170 ms over a 30 ms Bluetooth link, inside the default
/// 250 ms watchdog, and ride out the occasional bus glitch (nxt-python
/// retries three times).
pub const DEFAULT_MAX_TRIES: u32 = 5;
/// LSGETSTATUS polls answered "pending" before the transaction counts as
/// failed (nxt-python's `_ls_get_status` polls 30 times).
pub const DEFAULT_MAX_PENDING_POLLS: u32 = 30;

/// What [`SensorPoll`] reads and how patiently.
#[derive(Debug, Clone, PartialEq)]
pub struct PollConfig {
    /// Input port (0–3) of the HiTechnic angle sensor; None reads no angle.
    pub sensor_port: Option<u8>,
    /// Output port (0–2) whose rotation count is the cart encoder.
    pub encoder_port: u8,
    /// Consecutive failed reads of one sensor before it is lost. Fewer
    /// stop sooner on a dead sensor, more survive a noisier bus. Default
    /// [`DEFAULT_MAX_TRIES`].
    pub max_tries: u32,
    /// "Pending" answers to LSGETSTATUS before the transaction counts as one
    /// failed read. Default [`DEFAULT_MAX_PENDING_POLLS`].
    pub max_pending_polls: u32,
}

impl Default for PollConfig {
    fn default() -> Self {
        Self { sensor_port: Some(0), encoder_port: 0, max_tries: DEFAULT_MAX_TRIES, max_pending_polls: DEFAULT_MAX_PENDING_POLLS }
    }
}

/// The telegrams of one poll, written back to back, and the opcodes whose
/// replies come back, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Burst {
    /// Framed telegrams, concatenated.
    pub bytes: Vec<u8>,
    /// Opcodes of the replies to expect, in order.
    pub expect: Vec<u8>,
}

/// What one poll's replies gave.
#[derive(Debug, Clone, PartialEq)]
pub struct PollOutcome<T> {
    /// The encoder's rotation count, degrees, sampled at the burst's time.
    pub rotation_deg: Option<i32>,
    /// The angle, degrees (0–359), and the time of the burst whose LSWRITE
    /// started the I²C transaction that sampled it.
    pub angle_deg: Option<(u16, T)>,
    /// A failed read that will be retried.
    pub retrying: Option<ReplyError>,
}

/// Which of a poll's sensors was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolledSensor {
    /// The motor's tacho (GETOUTPUTSTATE).
    Encoder,
    /// The HiTechnic angle sensor (its I²C telegrams).
    AngleSensor,
}

impl PolledSensor {
    /// The sensor an opcode of a poll reads.
    pub fn of_opcode(opcode: u8) -> Self {
        if opcode == GET_OUTPUT_STATE {
            Self::Encoder
        } else {
            Self::AngleSensor
        }
    }
}

/// A sensor given up on after its retries.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLost {
    /// The sensor lost.
    pub sensor: PolledSensor,
    /// The last failure.
    pub error: ReplyError,
    /// Consecutive failed reads.
    pub tries: u32,
}

impl std::fmt::Display for SensorLost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} after {} tries", self.error, self.tries)
    }
}

/// Reads the angle sensor and the encoder with one round trip per poll.
///
/// Each poll is one [`Burst`]: while an I²C transaction is in flight it is
/// `[LSGETSTATUS, LSREAD, LSWRITE, GETOUTPUTSTATE]`: the status, the bytes
/// of the transaction started by the previous poll, the start of the next
/// one, and the tacho counts. The firmware executes them in order, so the
/// LSREAD's bytes are used only when the LSGETSTATUS just before it said
/// they were ready; while it says "pending" (a link faster than the ~5 ms
/// transaction) the next polls are `[LSGETSTATUS, GETOUTPUTSTATE]` until it
/// is done. Over a slow link the transaction finished long before the next
/// poll arrives, so every poll yields one angle and one encoder reading.
///
/// `T` is the caller's timestamp of a poll (the state machine never reads a clock).
#[derive(Debug, Clone)]
pub struct SensorPoll<T> {
    cfg: PollConfig,
    in_flight: Option<T>,
    pending: bool,
    pending_polls: u32,
    angle_failures: u32,
    encoder_failures: u32,
    expect: Vec<u8>,
}

impl<T: Copy> SensorPoll<T> {
    /// A poller with no transaction in flight.
    pub fn new(cfg: PollConfig) -> Self {
        Self { cfg, in_flight: None, pending: false, pending_polls: 0, angle_failures: 0, encoder_failures: 0, expect: Vec::new() }
    }

    /// The next poll's telegrams.
    pub fn burst(&mut self) -> Burst {
        let mut bytes = Vec::new();
        let mut expect = Vec::new();
        if let Some(p) = self.cfg.sensor_port {
            let mut push = |t: Vec<u8>, op| {
                bytes.extend(t);
                expect.push(op);
            };
            match (self.in_flight.is_some(), self.pending) {
                (true, true) => push(ls_get_status(p), LS_GET_STATUS),
                (true, false) => {
                    push(ls_get_status(p), LS_GET_STATUS);
                    push(ls_read(p), LS_READ);
                    push(ls_write_angle(p), LS_WRITE);
                }
                (false, _) => push(ls_write_angle(p), LS_WRITE),
            }
        }
        bytes.extend(get_output_state(self.cfg.encoder_port));
        expect.push(GET_OUTPUT_STATE);
        self.expect = expect.clone();
        Burst { bytes, expect }
    }

    fn angle_failed(&mut self, e: ReplyError, first: &mut Option<ReplyError>) {
        self.pending = false;
        self.pending_polls = 0;
        first.get_or_insert(e);
    }

    /// Takes the replies (telegrams without the length prefix) to the last
    /// [`Self::burst`], in order, with that poll's time `t`.
    pub fn on_replies(&mut self, replies: &[Vec<u8>], t: T) -> Result<PollOutcome<T>, SensorLost> {
        let mut out = PollOutcome { rotation_deg: None, angle_deg: None, retrying: None };
        let expect = std::mem::take(&mut self.expect);
        if replies.len() != expect.len() {
            let opcode = expect.get(replies.len()).or(expect.first()).copied().unwrap_or(GET_OUTPUT_STATE);
            let error = ReplyError::Malformed { opcode, detail: format!("{} replies to {} telegrams", replies.len(), expect.len()) };
            return Err(SensorLost { sensor: PolledSensor::of_opcode(opcode), error, tries: 1 });
        }
        let mut ready = false;
        // one failed poll is one try, however many of its replies failed
        let mut failed = None;
        for (&op, body) in expect.iter().zip(replies) {
            let reply = check_reply(body, op);
            match op {
                LS_GET_STATUS => match reply.and_then(ls_bytes_ready) {
                    Ok(n) if n >= HITECHNIC_ANGLE_BYTES => {
                        ready = true;
                        self.pending = false;
                    }
                    Ok(n) => {
                        self.in_flight = None;
                        self.angle_failed(ReplyError::Malformed { opcode: op, detail: format!("{n} bytes ready, {HITECHNIC_ANGLE_BYTES} expected") }, &mut failed);
                    }
                    Err(e) if e.status() == Some(STATUS_PENDING) => {
                        self.pending = true;
                        self.pending_polls += 1;
                        if self.pending_polls > self.cfg.max_pending_polls {
                            self.in_flight = None;
                            self.angle_failed(e, &mut failed);
                        }
                    }
                    Err(e) => {
                        self.in_flight = None;
                        self.angle_failed(e, &mut failed);
                    }
                },
                // a speculative LSREAD answered while the transaction was still pending: ignored
                LS_READ if !ready => {}
                LS_READ => match reply.and_then(hitechnic_angle_deg) {
                    Ok(deg) => {
                        let sampled = self.in_flight.take().unwrap_or(t);
                        out.angle_deg = Some((deg, sampled));
                        self.angle_failures = 0;
                        self.pending_polls = 0;
                    }
                    Err(e) => {
                        self.in_flight = None;
                        self.angle_failed(e, &mut failed);
                    }
                },
                LS_WRITE => match reply {
                    Ok(_) => {
                        self.in_flight = Some(t);
                        self.pending = false;
                    }
                    // the channel is still busy with the transaction in flight
                    Err(e) if e.status() == Some(STATUS_PENDING) && self.in_flight.is_some() => {}
                    Err(e) => self.angle_failed(e, &mut failed),
                },
                _ => match reply.and_then(rotation_count) {
                    Ok(deg) => {
                        out.rotation_deg = Some(deg);
                        self.encoder_failures = 0;
                    }
                    Err(e) => {
                        self.encoder_failures += 1;
                        if self.encoder_failures >= self.cfg.max_tries {
                            return Err(SensorLost { sensor: PolledSensor::Encoder, error: e, tries: self.encoder_failures });
                        }
                        out.retrying = Some(e);
                    }
                },
            }
        }
        if let Some(e) = failed {
            self.angle_failures += 1;
            if self.angle_failures >= self.cfg.max_tries {
                return Err(SensorLost { sensor: PolledSensor::AngleSensor, error: e, tries: self.angle_failures });
            }
            out.retrying = Some(e);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(op: u8, payload: &[u8]) -> Vec<u8> {
        let mut v = vec![REPLY, op, 0];
        v.extend_from_slice(payload);
        v
    }
    fn status(op: u8, s: u8) -> Vec<u8> {
        vec![REPLY, op, s]
    }
    fn gos(rotation: i32) -> Vec<u8> {
        let mut p = vec![0u8; 18];
        p.extend_from_slice(&rotation.to_le_bytes());
        ok(GET_OUTPUT_STATE, &p)
    }
    fn angle(a: u8, b: u8) -> Vec<u8> {
        let mut p = vec![2, a, b];
        p.resize(17, 0);
        ok(LS_READ, &p)
    }

    #[test]
    fn brake_coast_and_run_telegrams() {
        let t = set_output_state(1, &OutputState::brake(), false);
        // length 12; no reply; port B; power 0; ON|BRAKE|REGULATED; speed regulation; turn 0; RUNNING; limit 0
        assert_eq!(t, [12, 0, 0x80, 0x04, 1, 0, 0x07, 0x01, 0, 0x20, 0, 0, 0, 0]);
        let c = set_output_state(0, &OutputState::coast(), true);
        assert_eq!(c[2..], [0x00, 0x04, 0, 0, 0x00, 0x00, 0, 0x00, 0, 0, 0, 0]);
        let r = set_output_state(0, &OutputState::run(-40), false);
        assert_eq!(r[2..10], [0x80, 0x04, 0, (-40i8) as u8, 0x03, 0x00, 0, 0x20]);
        let (port, st) = parse_set_output_state(&t[2..]).unwrap();
        assert_eq!(port, 1);
        assert!(st.is_brake() && !OutputState::coast().is_brake() && !OutputState::run(0).is_brake());
    }

    #[test]
    fn replies_decode_and_errors_name_opcode_and_status() {
        let reply = gos(360);
        assert_eq!(rotation_count(check_reply(&reply, GET_OUTPUT_STATE).unwrap()).unwrap(), 360);
        let e = check_reply(&status(LS_GET_STATUS, 0xDD), LS_GET_STATUS).unwrap_err();
        assert_eq!(e.to_string(), "NXT error status 0xDD (communication bus error) for opcode 0x0E (LSGETSTATUS)");
        assert!(check_reply(&[0x02, 0x06, 0], LS_READ).is_err(), "wrong opcode");
        assert_eq!(hitechnic_angle_deg(check_reply(&angle(45, 1), LS_READ).unwrap()).unwrap(), 91);
        assert!(input_valid(&[0, 1, 0]).unwrap() && !input_valid(&[0, 0, 0]).unwrap());
        assert!(rotation_count(&[0; 5]).is_err());
    }

    #[test]
    fn poll_waits_out_the_pending_window_then_pipelines() {
        let mut p = SensorPoll::new(PollConfig::default());
        assert_eq!(p.burst().expect, [LS_WRITE, GET_OUTPUT_STATE], "first poll starts a transaction");
        let o = p.on_replies(&[ok(LS_WRITE, &[]), gos(10)], 1).unwrap();
        assert_eq!((o.rotation_deg, o.angle_deg), (Some(10), None));
        assert_eq!(p.burst().expect, [LS_GET_STATUS, LS_READ, LS_WRITE, GET_OUTPUT_STATE]);
        // a fast link: still pending; the speculative LSREAD and the LSWRITE are refused
        let o = p.on_replies(&[status(LS_GET_STATUS, STATUS_PENDING), status(LS_READ, STATUS_PENDING), status(LS_WRITE, STATUS_PENDING), gos(11)], 2).unwrap();
        assert_eq!((o.angle_deg, o.retrying), (None, None), "pending is not a failure");
        assert_eq!(p.burst().expect, [LS_GET_STATUS, GET_OUTPUT_STATE], "only the status until it is ready");
        let o = p.on_replies(&[ok(LS_GET_STATUS, &[2]), gos(12)], 3).unwrap();
        assert_eq!(o.angle_deg, None);
        assert_eq!(p.burst().expect, [LS_GET_STATUS, LS_READ, LS_WRITE, GET_OUTPUT_STATE]);
        let o = p.on_replies(&[ok(LS_GET_STATUS, &[2]), angle(45, 1), ok(LS_WRITE, &[]), gos(13)], 4).unwrap();
        assert_eq!(o.angle_deg, Some((91, 1)), "sampled by the LSWRITE of poll 1");
        p.burst();
        let o = p.on_replies(&[ok(LS_GET_STATUS, &[2]), angle(10, 0), ok(LS_WRITE, &[]), gos(14)], 5).unwrap();
        assert_eq!(o.angle_deg, Some((20, 4)));
    }

    #[test]
    fn poll_survives_a_glitch_and_gives_up_after_its_tries() {
        let mut p = SensorPoll::new(PollConfig::default());
        p.burst();
        p.on_replies(&[ok(LS_WRITE, &[]), gos(0)], 0).unwrap();
        p.burst();
        let o = p.on_replies(&[status(LS_GET_STATUS, 0xDD), status(LS_READ, 0xDD), ok(LS_WRITE, &[]), gos(0)], 1).unwrap();
        assert_eq!(o.retrying.and_then(|e| e.status()), Some(0xDD));
        p.burst();
        let o = p.on_replies(&[ok(LS_GET_STATUS, &[2]), angle(1, 0), ok(LS_WRITE, &[]), gos(0)], 2).unwrap();
        assert_eq!(o.angle_deg, Some((2, 1)), "the read after the glitch succeeds");
        // a bus that keeps failing
        let mut lost = None;
        for k in 0..10 {
            let b = p.burst();
            let replies: Vec<Vec<u8>> = b.expect.iter().map(|&op| if op == GET_OUTPUT_STATE { gos(0) } else { status(op, 0xDD) }).collect();
            if let Err(e) = p.on_replies(&replies, 3 + k) {
                lost = Some((k, e));
                break;
            }
        }
        let (k, e) = lost.expect("declared lost");
        assert_eq!(k + 1, DEFAULT_MAX_TRIES as usize, "after {DEFAULT_MAX_TRIES} consecutive failures");
        assert!(e.to_string().contains("0xDD") && e.to_string().contains("after 5 tries"), "{e}");
        assert_eq!(e.sensor, PolledSensor::AngleSensor);
        // a motor port that keeps failing: the encoder is the one lost
        let mut p = SensorPoll::new(PollConfig { sensor_port: None, ..PollConfig::default() });
        let e = (0..10)
            .find_map(|k| {
                p.burst();
                p.on_replies(&[status(GET_OUTPUT_STATE, 0xEC)], k).err()
            })
            .expect("declared lost");
        assert_eq!((e.sensor, e.tries), (PolledSensor::Encoder, DEFAULT_MAX_TRIES));
        // a burst answered short: the first telegram unanswered names its sensor
        let mut p = SensorPoll::new(PollConfig::default());
        p.burst();
        assert_eq!(p.on_replies(&[], 0).unwrap_err().sensor, PolledSensor::AngleSensor);
        p.burst();
        assert_eq!(p.on_replies(&[ok(LS_WRITE, &[])], 1).unwrap_err().sensor, PolledSensor::Encoder);
    }

    #[test]
    fn poll_counts_a_transaction_that_never_completes() {
        let cfg = PollConfig { max_pending_polls: 3, max_tries: 2, ..PollConfig::default() };
        let mut p = SensorPoll::new(cfg);
        p.burst();
        p.on_replies(&[ok(LS_WRITE, &[]), gos(0)], 0).unwrap();
        let mut failures = 0;
        for k in 0..20 {
            let b = p.burst();
            let replies: Vec<Vec<u8>> = b.expect.iter().map(|&op| if op == GET_OUTPUT_STATE { gos(0) } else { status(op, STATUS_PENDING) }).collect();
            match p.on_replies(&replies, k) {
                Ok(o) => failures += o.retrying.is_some() as u32,
                Err(e) => {
                    assert_eq!(e.error.status(), Some(STATUS_PENDING));
                    assert_eq!(failures, 1);
                    return;
                }
            }
        }
        panic!("a transaction pending forever must end in an error");
    }
}
