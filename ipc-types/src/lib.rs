//! Wire types of the formation tick protocol.
//!
//! Every message is `#[repr(C)]`, holds only fixed-size plain data and carries a [`Header`]
//! with the run id and the tick, so a subscriber can reject anything from another run or for
//! another tick. The iceoryx2 type names carry [`PROTOCOL_VERSION`]: a participant built
//! against another layout cannot connect to a service of this one. `docs/ipc.md` lists every
//! field with its offset.
//!
//! The participants in `services` take and return these types directly, so the in-process
//! runner and the processes exchange exactly the same bytes.

use iceoryx2::prelude::ZeroCopySend;

pub mod names;

/// Version of the message layouts below. Bump it with any change of a field.
pub const PROTOCOL_VERSION: u32 = 2;

/// The most obstacles one scan reports (the nearest ones first).
pub const MAX_SCAN_HITS: usize = 8;

/// Which robot a message is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, ZeroCopySend)]
#[repr(C)]
pub struct RobotId {
    /// [`RobotId::LEADER`], [`RobotId::VIRTUAL`] or [`RobotId::FOLLOWER`].
    pub role: u32,
    /// 1-based index for virtual robots and followers (RV1, RF1, ...), 0 for the leader.
    pub index: u32,
}

impl RobotId {
    pub const LEADER: u32 = 0;
    pub const VIRTUAL: u32 = 1;
    pub const FOLLOWER: u32 = 2;

    #[inline]
    pub const fn leader() -> Self {
        Self {
            role: Self::LEADER,
            index: 0,
        }
    }
    #[inline]
    pub const fn virtual_robot(index: u32) -> Self {
        Self {
            role: Self::VIRTUAL,
            index,
        }
    }
    #[inline]
    pub const fn follower(index: u32) -> Self {
        Self {
            role: Self::FOLLOWER,
            index,
        }
    }

    /// The paper's name: `RL`, `RV1`, `RF2`, ...
    pub fn name(&self) -> String {
        match self.role {
            Self::LEADER => "RL".to_string(),
            Self::VIRTUAL => format!("RV{}", self.index),
            Self::FOLLOWER => format!("RF{}", self.index),
            other => format!("R?{other}.{}", self.index),
        }
    }

    /// Parses `RL`, `RV<n>` or `RF<n>` (n ≥ 1).
    pub fn parse(name: &str) -> Option<Self> {
        if name == "RL" {
            return Some(Self::leader());
        }
        let (role, rest) = if let Some(rest) = name.strip_prefix("RV") {
            (Self::VIRTUAL, rest)
        } else if let Some(rest) = name.strip_prefix("RF") {
            (Self::FOLLOWER, rest)
        } else {
            return None;
        };
        // digits only, no sign and no leading zero: `RF01` is not `RF1`
        if rest.is_empty() || rest.starts_with('0') || !rest.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let index: u32 = rest.parse().ok()?;
        Some(Self { role, index })
    }
}

/// First field of every message (and the user header of a [`Snapshot`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.Header")]
pub struct Header {
    /// Random id of the run; messages of another run are rejected.
    pub run_id: u64,
    /// Tick k; the message is about t_k = k·dt.
    pub tick: u64,
}

impl Header {
    #[inline]
    pub const fn new(run_id: u64, tick: u64) -> Self {
        Self { run_id, tick }
    }
}

/// Published by the clock to start tick k.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.Tick")]
pub struct Tick {
    pub header: Header,
    /// Simulated time t_k = k·dt in seconds.
    pub t: f64,
    /// 1 on the last tick of the run, 0 otherwise.
    pub last: u32,
    pub _pad: u32,
}

/// Pose and wheel speeds of a robot at t_k (axle midpoint, `docs/design.md` §1).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.RobotState")]
pub struct RobotState {
    pub header: Header,
    pub robot: RobotId,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Right wheel speed ω_R in rad/s.
    pub omega_r: f64,
    /// Left wheel speed ω_L in rad/s.
    pub omega_l: f64,
}

/// What a controller computed at tick k, for logs, metrics and figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
pub struct Diagnostics {
    /// The reference point the robot's point P tracks.
    pub ref_x: f64,
    pub ref_y: f64,
    /// Kinematic error: reference point minus P.
    pub e_x: f64,
    pub e_y: f64,
    /// Saturated wheel-speed reference η_r.
    pub eta_ref_r: f64,
    pub eta_ref_l: f64,
    /// Avoidance offset (x_H, y_H) of eq 12 (zero for the leader and virtual robots).
    pub offset_x: f64,
    pub offset_y: f64,
    /// Disturbance estimate τ_es of the observer (zero when it is off).
    pub tau_es_r: f64,
    pub tau_es_l: f64,
}

/// A virtual robot's own state at t_k, and what it computed for the step to t_{k+1}.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.VirtualState")]
pub struct VirtualState {
    pub header: Header,
    pub robot: RobotId,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub omega_r: f64,
    pub omega_l: f64,
    /// Torque it applied to itself over [t_k, t_{k+1}].
    pub tau_r: f64,
    pub tau_l: f64,
    pub diag: Diagnostics,
}

impl VirtualState {
    /// Its pose and wheel speeds, as a [`RobotState`].
    #[inline]
    pub fn robot_state(&self) -> RobotState {
        RobotState {
            header: self.header,
            robot: self.robot,
            x: self.x,
            y: self.y,
            theta: self.theta,
            omega_r: self.omega_r,
            omega_l: self.omega_l,
        }
    }
}

/// One obstacle seen by a follower's range sensor.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
pub struct ScanHit {
    /// Index of the obstacle in the scenario.
    pub obstacle: u32,
    pub _pad: u32,
    /// Distance from the robot's point P to the obstacle's centre (m).
    pub range: f64,
    /// World-frame direction from P to the obstacle's centre (rad).
    pub bearing: f64,
    /// The obstacle's radius (m).
    pub radius: f64,
}

/// A follower's range-sensor reading at t_k: every obstacle whose edge is within range.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.Scan")]
pub struct Scan {
    pub header: Header,
    pub robot: RobotId,
    /// How many entries of `hits` are valid.
    pub count: u32,
    pub _pad: u32,
    pub hits: [ScanHit; MAX_SCAN_HITS],
}

impl Scan {
    #[inline]
    pub fn hits(&self) -> &[ScanHit] {
        let n = (self.count as usize).min(MAX_SCAN_HITS);
        &self.hits[..n]
    }
}

/// Wheel torques a physical robot's controller asks the world to apply over [t_k, t_{k+1}].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.Command")]
pub struct Command {
    pub header: Header,
    pub robot: RobotId,
    pub tau_r: f64,
    pub tau_l: f64,
    pub diag: Diagnostics,
}

/// The tick of an [`Ack`] that says "my ports are open, start the run".
pub const READY: u64 = u64::MAX;

/// A participant's acknowledgement that it has finished tick k (or is [`READY`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation.v2.Ack")]
pub struct Ack {
    pub header: Header,
    /// Index of the participant in the run's list of those that ack (`docs/ipc.md`).
    pub participant: u32,
    /// Messages this participant rejected so far (another run, or a tick already past).
    pub rejected: u32,
    /// Nanoseconds spent in `step`.
    pub compute_ns: u64,
    /// Nanoseconds spent waiting for this tick's inputs.
    pub wait_ns: u64,
}

/// A participant's whole resumable state after tick k (bincode of its serde state struct),
/// published every tick so a restarted process can continue exactly where this one stopped.
///
/// Its size depends on the run (the world's grows with the followers, a follower's with the
/// obstacles), so it is not a fixed-size type: over iceoryx2 it travels as a slice of bytes
/// (`[u8]`, type name `u8`) whose user header is the [`Header`], with room for
/// [`Snapshot::capacity`] bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Snapshot {
    pub header: Header,
    pub data: Vec<u8>,
}

impl Snapshot {
    pub fn bytes(&self) -> &[u8] {
        &self.data
    }

    /// Bytes a snapshot of a run with `followers` followers and `obstacles` obstacles may need:
    /// the world holds 40 bytes per physical robot; a follower's planner remembers up to one
    /// index per obstacle; the rest (observer, integrators, one manoeuvre) is fixed. The bound
    /// is checked against the largest states in `services` (`snapshot_capacity_holds_the_largest_states`).
    pub const fn capacity(followers: usize, obstacles: usize) -> usize {
        1024 + 48 * (followers + 1) + 8 * obstacles
    }
}

/// What a stream of the tick protocol carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Payload {
    Tick,
    RobotState,
    VirtualState,
    Scan,
    Command,
    Ack,
    Snapshot,
}

impl Payload {
    pub fn name(self) -> &'static str {
        match self {
            Payload::Tick => "Tick",
            Payload::RobotState => "RobotState",
            Payload::VirtualState => "VirtualState",
            Payload::Scan => "Scan",
            Payload::Command => "Command",
            Payload::Ack => "Ack",
            Payload::Snapshot => "Snapshot",
        }
    }
}

/// Any message of the tick protocol: what a transport carries and a participant steps on.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Tick(Tick),
    State(RobotState),
    Virtual(VirtualState),
    Scan(Scan),
    Command(Command),
    Ack(Ack),
    Snapshot(Snapshot),
}

impl Message {
    #[inline]
    pub fn header(&self) -> &Header {
        match self {
            Message::Tick(m) => &m.header,
            Message::State(m) => &m.header,
            Message::Virtual(m) => &m.header,
            Message::Scan(m) => &m.header,
            Message::Command(m) => &m.header,
            Message::Ack(m) => &m.header,
            Message::Snapshot(m) => &m.header,
        }
    }

    /// The header to change: a message recorded in one run sent again in another (a replay).
    pub fn header_mut(&mut self) -> &mut Header {
        match self {
            Message::Tick(m) => &mut m.header,
            Message::State(m) => &mut m.header,
            Message::Virtual(m) => &mut m.header,
            Message::Scan(m) => &mut m.header,
            Message::Command(m) => &mut m.header,
            Message::Ack(m) => &mut m.header,
            Message::Snapshot(m) => &mut m.header,
        }
    }

    #[inline]
    pub fn payload(&self) -> Payload {
        match self {
            Message::Tick(_) => Payload::Tick,
            Message::State(_) => Payload::RobotState,
            Message::Virtual(_) => Payload::VirtualState,
            Message::Scan(_) => Payload::Scan,
            Message::Command(_) => Payload::Command,
            Message::Ack(_) => Payload::Ack,
            Message::Snapshot(_) => Payload::Snapshot,
        }
    }

    /// The robot the message is about, if any.
    #[inline]
    pub fn robot(&self) -> Option<RobotId> {
        match self {
            Message::State(m) => Some(m.robot),
            Message::Virtual(m) => Some(m.robot),
            Message::Scan(m) => Some(m.robot),
            Message::Command(m) => Some(m.robot),
            Message::Tick(_) | Message::Ack(_) | Message::Snapshot(_) => None,
        }
    }
}

impl Message {
    /// Puts a copy of `m` in `slot`, overwriting the payload where it lies when `slot` already
    /// holds a message of the same type (a copy of the payload, not of a whole `Message`).
    #[inline]
    pub fn copy_into(&self, slot: &mut Option<Message>) {
        match (slot.as_mut(), self) {
            (Some(Message::Tick(a)), Message::Tick(b)) => *a = *b,
            (Some(Message::State(a)), Message::State(b)) => *a = *b,
            (Some(Message::Virtual(a)), Message::Virtual(b)) => *a = *b,
            (Some(Message::Scan(a)), Message::Scan(b)) => *a = *b,
            (Some(Message::Command(a)), Message::Command(b)) => *a = *b,
            (Some(Message::Ack(a)), Message::Ack(b)) => *a = *b,
            _ => *slot = Some(self.clone()),
        }
    }
}

impl Stamped for Message {
    #[inline]
    fn header(&self) -> &Header {
        Message::header(self)
    }
}

impl Message {
    /// Appends the message's bytes for a byte transport (sockets, the network): a plain wire
    /// type exactly as laid out (`docs/ipc.md`), a snapshot as its header, then its data.
    pub fn write_bytes(&self, out: &mut Vec<u8>) {
        match self {
            Message::Tick(m) => out.extend_from_slice(m.as_bytes()),
            Message::State(m) => out.extend_from_slice(m.as_bytes()),
            Message::Virtual(m) => out.extend_from_slice(m.as_bytes()),
            Message::Scan(m) => out.extend_from_slice(m.as_bytes()),
            Message::Command(m) => out.extend_from_slice(m.as_bytes()),
            Message::Ack(m) => out.extend_from_slice(m.as_bytes()),
            Message::Snapshot(m) => {
                out.extend_from_slice(m.header.as_bytes());
                out.extend_from_slice(&m.data);
            }
        }
    }

    /// A message of `payload` from the bytes [`Message::write_bytes`] made, or `None` if they
    /// are not one.
    pub fn from_bytes(payload: Payload, bytes: &[u8]) -> Option<Message> {
        Some(match payload {
            Payload::Tick => Message::Tick(Tick::from_bytes(bytes)?),
            Payload::RobotState => Message::State(RobotState::from_bytes(bytes)?),
            Payload::VirtualState => Message::Virtual(VirtualState::from_bytes(bytes)?),
            Payload::Scan => Message::Scan(Scan::from_bytes(bytes)?),
            Payload::Command => Message::Command(Command::from_bytes(bytes)?),
            Payload::Ack => Message::Ack(Ack::from_bytes(bytes)?),
            Payload::Snapshot => {
                let h = std::mem::size_of::<Header>();
                Message::Snapshot(Snapshot {
                    header: Header::from_bytes(bytes.get(..h)?)?,
                    data: bytes[h..].to_vec(),
                })
            }
        })
    }
}

/// A fixed-size wire type, and the [`Message`] it travels as.
pub trait Carried: Plain + Stamped {
    const PAYLOAD: Payload;
    fn into_message(self) -> Message;
    fn from_message(m: &Message) -> Option<Self>;
    /// The payload of `m` where it lies, if `m` is one of this type.
    fn of(m: &Message) -> Option<&Self>;
    /// The payload of `m` to overwrite in place, if `m` is one of this type.
    fn in_message(m: &mut Message) -> Option<&mut Self>;
}

macro_rules! carried {
    ($($t:ident => $variant:ident),*) => {$(
        impl Carried for $t {
            const PAYLOAD: Payload = Payload::$t;
            #[inline]
            fn into_message(self) -> Message {
                Message::$variant(self)
            }
            #[inline]
            fn from_message(m: &Message) -> Option<Self> {
                match m {
                    Message::$variant(x) => Some(*x),
                    _ => None,
                }
            }
            #[inline]
            fn of(m: &Message) -> Option<&Self> {
                match m {
                    Message::$variant(x) => Some(x),
                    _ => None,
                }
            }
            #[inline]
            fn in_message(m: &mut Message) -> Option<&mut Self> {
                match m {
                    Message::$variant(x) => Some(x),
                    _ => None,
                }
            }
        }
        impl From<$t> for Message {
            #[inline]
            fn from(m: $t) -> Message {
                Message::$variant(m)
            }
        }
    )*};
}
carried!(Tick => Tick, RobotState => State, VirtualState => Virtual, Scan => Scan, Command => Command, Ack => Ack);

/// Every message starts with a [`Header`].
pub trait Stamped {
    fn header(&self) -> &Header;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            #[inline]
            fn header(&self) -> &Header {
                &self.header
            }
        }
    )*};
}
stamped!(Tick, RobotState, VirtualState, Scan, Command, Ack, Snapshot);

/// Plain data: `#[repr(C)]`, no padding, every bit pattern a valid value. Such a message can be
/// sent as its bytes over a byte transport (the benchmark's Unix-socket baseline) and read back.
///
/// # Safety
/// Implement only for types whose layout has no gaps (checked for the wire types by
/// `wire_types_have_no_padding`) and whose fields are integers, floats or arrays of them.
pub unsafe trait Plain: Copy + 'static {
    /// The message's bytes, as they lie in memory.
    #[inline]
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: Plain types have no padding, so every byte is initialised
        unsafe {
            std::slice::from_raw_parts(
                self as *const Self as *const u8,
                std::mem::size_of::<Self>(),
            )
        }
    }

    /// A message from exactly `size_of::<Self>()` bytes.
    #[inline]
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        (bytes.len() == std::mem::size_of::<Self>())
            // SAFETY: the length matches and any bit pattern is a valid Plain value
            .then(|| unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const Self) })
    }
}

macro_rules! plain {
    ($($t:ty),*) => {$(
        // SAFETY: repr(C) of integers and floats only, without gaps (see the layout test)
        unsafe impl Plain for $t {}
    )*};
}
plain!(
    Tick,
    RobotState,
    VirtualState,
    Scan,
    Command,
    Ack,
    Header,
    u64
);

/// One field of a wire type: name, C type, byte offset and size.
pub struct Field {
    pub name: &'static str,
    pub ty: &'static str,
    pub offset: usize,
    pub size: usize,
}

macro_rules! fields {
    ($t:ty { $($f:ident : $ty:literal),* $(,)? }) => {
        vec![$(Field {
            name: stringify!($f),
            ty: $ty,
            offset: std::mem::offset_of!($t, $f),
            size: {
                fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize { std::mem::size_of::<F>() }
                size_of_field(|x: &$t| &x.$f)
            },
        }),*]
    };
}

/// One wire type: its name, iceoryx2 type name, size, alignment and fields.
pub struct Layout {
    pub name: &'static str,
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<Field>,
}

macro_rules! layout {
    ($t:ident, $type_name:literal, { $($body:tt)* }) => {
        Layout {
            name: stringify!($t),
            type_name: $type_name,
            size: std::mem::size_of::<$t>(),
            align: std::mem::align_of::<$t>(),
            fields: fields!($t { $($body)* }),
        }
    };
}

/// Every wire type, for `docs/ipc.md`.
pub fn layouts() -> Vec<Layout> {
    vec![
        layout!(Header, "formation.v2.Header", { run_id: "u64", tick: "u64" }),
        layout!(RobotId, "(embedded)", { role: "u32", index: "u32" }),
        layout!(Tick, "formation.v2.Tick", { header: "Header", t: "f64", last: "u32", _pad: "u32" }),
        layout!(RobotState, "formation.v2.RobotState", {
            header: "Header", robot: "RobotId", x: "f64", y: "f64", theta: "f64",
            omega_r: "f64", omega_l: "f64",
        }),
        layout!(Diagnostics, "(embedded)", {
            ref_x: "f64", ref_y: "f64", e_x: "f64", e_y: "f64", eta_ref_r: "f64",
            eta_ref_l: "f64", offset_x: "f64", offset_y: "f64", tau_es_r: "f64", tau_es_l: "f64",
        }),
        layout!(VirtualState, "formation.v2.VirtualState", {
            header: "Header", robot: "RobotId", x: "f64", y: "f64", theta: "f64",
            omega_r: "f64", omega_l: "f64", tau_r: "f64", tau_l: "f64", diag: "Diagnostics",
        }),
        layout!(ScanHit, "(embedded)", {
            obstacle: "u32", _pad: "u32", range: "f64", bearing: "f64", radius: "f64",
        }),
        layout!(Scan, "formation.v2.Scan", {
            header: "Header", robot: "RobotId", count: "u32", _pad: "u32", hits: "ScanHit[8]",
        }),
        layout!(Command, "formation.v2.Command", {
            header: "Header", robot: "RobotId", tau_r: "f64", tau_l: "f64", diag: "Diagnostics",
        }),
        layout!(Ack, "formation.v2.Ack", {
            header: "Header", participant: "u32", rejected: "u32", compute_ns: "u64",
            wait_ns: "u64",
        }),
    ]
}

/// The layout tables of `docs/ipc.md`.
pub fn layout_markdown() -> String {
    let mut s = String::new();
    for l in layouts() {
        s.push_str(&format!(
            "### {}\n\niceoryx2 type name `{}`, {} bytes, alignment {}.\n\n| offset | size | field | type |\n|---|---|---|---|\n",
            l.name, l.type_name, l.size, l.align
        ));
        for f in l.fields {
            s.push_str(&format!(
                "| {} | {} | `{}` | {} |\n",
                f.offset, f.size, f.name, f.ty
            ));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn docs_ipc_md_has_the_current_layouts() {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/ipc.md"))
            .expect("docs/ipc.md");
        let tables = layout_markdown();
        assert!(
            doc.contains(&tables),
            "docs/ipc.md is out of date; its layout section must read:\n\n{tables}"
        );
    }

    #[test]
    fn wire_types_have_no_padding() {
        for l in layouts() {
            let mut end = 0;
            for f in &l.fields {
                assert_eq!(f.offset, end, "{}: a gap before {}", l.name, f.name);
                end += f.size;
            }
            assert_eq!(end, l.size, "{}: padding at the end", l.name);
        }
    }

    #[test]
    fn every_message_round_trips_through_its_bytes() {
        let h = Header::new(3, 9);
        let all = [
            Message::Ack(Ack {
                header: h,
                participant: 1,
                rejected: 2,
                compute_ns: 3,
                wait_ns: 4,
            }),
            Message::Snapshot(Snapshot {
                header: h,
                data: vec![1, 2, 3],
            }),
            Message::Tick(Tick {
                header: h,
                t: 0.5,
                last: 1,
                _pad: 0,
            }),
        ];
        for m in all {
            let mut bytes = Vec::new();
            m.write_bytes(&mut bytes);
            assert_eq!(Message::from_bytes(m.payload(), &bytes), Some(m.clone()));
            assert_eq!(
                Message::from_bytes(m.payload(), &bytes[..bytes.len() - 1]).is_some(),
                m.payload() == Payload::Snapshot
            );
        }
    }

    #[test]
    fn plain_messages_round_trip_through_bytes() {
        let a = Ack {
            header: Header::new(7, 42),
            participant: 3,
            rejected: 1,
            compute_ns: 99,
            wait_ns: 5,
        };
        assert_eq!(Ack::from_bytes(a.as_bytes()), Some(a));
        assert_eq!(Ack::from_bytes(&a.as_bytes()[1..]), None);
    }

    #[test]
    fn type_names_carry_the_protocol_version() {
        for l in layouts() {
            assert!(
                l.type_name == "(embedded)"
                    || l.type_name
                        .starts_with(&format!("formation.v{PROTOCOL_VERSION}."))
            );
        }
    }

    #[test]
    fn robot_names_round_trip() {
        for id in [
            RobotId::leader(),
            RobotId::virtual_robot(3),
            RobotId::follower(12),
        ] {
            assert_eq!(RobotId::parse(&id.name()), Some(id));
        }
        for bad in ["RF0", "RX1", "RF01", "RF+1", "RF", "RF1 ", "RF99999999999"] {
            assert_eq!(RobotId::parse(bad), None, "{bad}");
        }
    }
}
