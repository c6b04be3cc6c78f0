//! The encoding of a bridged message: a 32-byte [`Header`], then the message's own `#[repr(C)]`
//! bytes (docs/wire-types.md), read back through `bytemuck` (the messages are `Pod`: plain
//! numbers, no padding, every bit pattern a value), then checked. Nothing is serialised: the
//! bytes on Zenoh are the bytes in shared memory.
//!
//! The header says which protocol, which message and which host sent it, and carries an origin
//! tag: HMAC-SHA-256 (truncated to 128 bits) under the sending host's key, over the Zenoh key,
//! the header and the message. A receiver accepts a service only from the one host that runs its
//! writer, so a session that is not that host's agent cannot deliver, say, a robot's commands:
//! it does not hold that host's key. Zenoh's own source info cannot prove this: it is whatever the
//! sender chose to attach (docs/hosts.md, "The command-origin check").

use bytemuck::{Pod, Zeroable};
use common::messages::{
    all_finite, curve_kind, liveness, Command, ExecOrder, FleetHeader, LeaderState, Mission,
    Neighbours, Pose, ProcessEntry, ProcessReport, RingNote, MAX_NEIGHBOURS,
};
use hmac::{Hmac, Mac};
use iceoryx2::prelude::ZeroCopySend;
use sha2::Sha256;

/// `RLZB` read as a little-endian u32: a peer of the other byte order reads it reversed, so a
/// byte-order mismatch is a clear error instead of garbage numbers.
pub const MAGIC: u32 = u32::from_le_bytes(*b"RLZB");

/// The bridge protocol's version: bump it with any change of the header, of a bridged message's
/// layout or of the tag.
pub const VERSION: u16 = 4;

pub const TAG_LEN: usize = 16;

/// What precedes every bridged message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Header {
    pub magic: u32,
    pub version: u16,
    /// The sender's index in the scenario's `[[hosts]]`.
    pub host: u16,
    /// `Wire::KIND` of the message that follows.
    pub kind: u16,
    pub _pad: u16,
    /// `size_of` the message that follows.
    pub len: u32,
    pub tag: [u8; TAG_LEN],
}

pub const HEADER_LEN: usize = core::mem::size_of::<Header>();

/// A message that may cross hosts.
pub trait Wire: Pod + ZeroCopySend + core::fmt::Debug {
    /// Names the message in the header, so that a message of one type never reads as another.
    const KIND: u16;
    const NAME: &'static str;

    /// Every float of the message is finite.
    fn finite(&self) -> bool;

    /// The robot the message is of or for, for the messages that say.
    fn robot(&self) -> Option<u32>;

    /// Any further check of the message's own fields.
    fn check_fields(&self) -> Result<(), DecodeError> {
        Ok(())
    }

    /// The simulated time of the frame the message belongs to, for the messages that say.
    fn sim_time(&self) -> Option<f64> {
        None
    }
}

impl Wire for Pose {
    const KIND: u16 = 1;
    const NAME: &'static str = "Pose";
    fn finite(&self) -> bool {
        self.t_capture.is_finite() && all_finite(&[self.q, self.v])
    }
    fn robot(&self) -> Option<u32> {
        Some(self.robot)
    }
    fn sim_time(&self) -> Option<f64> {
        Some(self.t_capture)
    }
}

impl Wire for Neighbours {
    const KIND: u16 = 2;
    const NAME: &'static str = "Neighbours";
    fn finite(&self) -> bool {
        all_finite(&self.rel)
    }
    fn robot(&self) -> Option<u32> {
        Some(self.robot)
    }
    fn check_fields(&self) -> Result<(), DecodeError> {
        if self.count as usize > MAX_NEIGHBOURS {
            return Err(DecodeError::Count { count: self.count });
        }
        Ok(())
    }
}

impl Wire for LeaderState {
    const KIND: u16 = 3;
    const NAME: &'static str = "LeaderState";
    fn finite(&self) -> bool {
        self.t_capture.is_finite() && all_finite(&[self.q, self.v])
    }
    fn robot(&self) -> Option<u32> {
        None
    }
}

impl Wire for Command {
    const KIND: u16 = 4;
    const NAME: &'static str = "Command";
    fn finite(&self) -> bool {
        all_finite(&[
            self.u,
            self.tracking,
            self.damping,
            self.avoidance,
            self.circulation,
            self.centripetal,
        ])
    }
    fn robot(&self) -> Option<u32> {
        Some(self.robot)
    }
}

impl Wire for RingNote {
    const KIND: u16 = 5;
    const NAME: &'static str = "RingNote";
    fn finite(&self) -> bool {
        true
    }
    fn robot(&self) -> Option<u32> {
        None
    }
    fn check_fields(&self) -> Result<(), DecodeError> {
        if self.urgent > 1 || self.source as usize >= common::doorbell::SOURCES {
            return Err(DecodeError::Ring {
                id: self.source,
                urgent: self.urgent,
            });
        }
        Ok(())
    }
}

impl Wire for Mission {
    const KIND: u16 = 9;
    const NAME: &'static str = "Mission";
    fn finite(&self) -> bool {
        all_finite(&[
            self.center,
            self.semi_axes,
            [self.k, self.b],
            [self.omega, 0.0],
        ])
    }
    fn robot(&self) -> Option<u32> {
        None
    }
    fn check_fields(&self) -> Result<(), DecodeError> {
        if self.kind > curve_kind::ELLIPSE {
            return Err(DecodeError::Code {
                name: Self::NAME,
                field: "kind",
                value: self.kind,
            });
        }
        Ok(())
    }
}

impl Wire for ExecOrder {
    const KIND: u16 = 7;
    const NAME: &'static str = "ExecOrder";
    fn finite(&self) -> bool {
        true
    }
    fn robot(&self) -> Option<u32> {
        None
    }
    fn check_fields(&self) -> Result<(), DecodeError> {
        let code = |field, value| DecodeError::Code {
            name: Self::NAME,
            field,
            value,
        };
        if self.op > common::messages::exec_op::LAST {
            return Err(code("op", self.op));
        }
        if self.batch > 1 {
            return Err(code("batch", self.batch));
        }
        Ok(())
    }
}

impl Wire for ProcessReport {
    const KIND: u16 = 8;
    const NAME: &'static str = "ProcessReport";
    fn finite(&self) -> bool {
        self.cpu_seconds.is_finite() && self.wall_seconds.is_finite()
    }
    fn robot(&self) -> Option<u32> {
        None
    }
    fn check_fields(&self) -> Result<(), DecodeError> {
        if self.kind > common::messages::process_report::LAST {
            return Err(DecodeError::Code {
                name: Self::NAME,
                field: "kind",
                value: self.kind,
            });
        }
        Ok(())
    }
}

/// `Header::kind` of `station/fleet`: its header, then one `ProcessEntry` per robot and the
/// tracker (a slice, so not a `Wire` type of a fixed size).
pub const FLEET_KIND: u16 = 6;

const FLEET_HEADER_LEN: usize = core::mem::size_of::<FleetHeader>();

/// The body length of `station/fleet` with `entries` entries.
pub fn fleet_len(entries: usize) -> usize {
    FLEET_HEADER_LEN + entries * core::mem::size_of::<ProcessEntry>()
}

/// Why a message from the network was not delivered.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{got} bytes, expected {want} (header and {name})")]
    Size {
        got: usize,
        want: usize,
        name: &'static str,
    },
    #[error("message kind {got} where kind {want} ({name}) was expected")]
    Kind {
        got: u16,
        want: u16,
        name: &'static str,
    },
    #[error("liveness {value} in station/fleet: not running, stopped or down")]
    Liveness { value: u32 },
    #[error("a ring with source {id} and urgency {urgent}: no doorbell has either")]
    Ring { id: u32, urgent: u32 },
    #[error("neighbour count {count} is more than the {MAX_NEIGHBOURS} a view holds")]
    Count { count: u32 },
    #[error("magic {got:#010x}, expected {MAGIC:#010x}: not a ringleader bridge message, or another byte order")]
    Magic { got: u32 },
    #[error("bridge protocol version {got}, this ringleader speaks {VERSION}: both hosts need the same ringleader version")]
    Version { got: u16 },
    #[error("sent as host {claimed}; only host {expected} writes this service")]
    ForeignHost { claimed: u16, expected: u16 },
    #[error("the origin tag does not verify under host {expected}'s key")]
    Tag { expected: u16 },
    #[error("a {name} with a NaN or infinite number")]
    NonFinite { name: &'static str },
    #[error("robot {robot} is not a robot of this fleet ({robots} robots)")]
    UnknownRobot { robot: u32, robots: usize },
    #[error("robot {robot} on the service of robot {expected}")]
    WrongRobot { robot: u32, expected: usize },
    #[error("{name}.{field} = {value}: not one this ringleader knows")]
    Code {
        name: &'static str,
        field: &'static str,
        value: u32,
    },
}

/// Which counter a refused message adds to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    Size,
    Version,
    Nan,
    UnknownRobot,
    Foreign,
}

impl DecodeError {
    pub fn dropped(&self) -> Dropped {
        match self {
            DecodeError::Size { .. }
            | DecodeError::Kind { .. }
            | DecodeError::Count { .. }
            | DecodeError::Ring { .. }
            | DecodeError::Liveness { .. }
            | DecodeError::Code { .. } => Dropped::Size,
            DecodeError::Magic { .. } | DecodeError::Version { .. } => Dropped::Version,
            DecodeError::ForeignHost { .. } | DecodeError::Tag { .. } => Dropped::Foreign,
            DecodeError::NonFinite { .. } => Dropped::Nan,
            DecodeError::UnknownRobot { .. } | DecodeError::WrongRobot { .. } => {
                Dropped::UnknownRobot
            }
        }
    }
}

/// A host's secret for origin tags. Whoever holds it can speak as the host, so the agent of a
/// host holds its own key and the keys of the hosts whose services it receives, nothing more.
#[derive(Clone, PartialEq, Eq)]
pub struct HostKey([u8; 32]);

impl HostKey {
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        HostKey(bytes)
    }

    /// A fresh random key (the OS-seeded CSPRNG of `rand`).
    pub fn generate() -> Self {
        HostKey(rand::random())
    }

    /// The MAC state after the key and `key_expr`, which every message of one key shares:
    /// each message then costs only its own bytes (SHA-NI where the CPU has it).
    fn keyed(&self, key_expr: &str) -> Hmac<Sha256> {
        // A key of any length is valid for HMAC: `new_from_slice` cannot fail on 32 bytes.
        let mut mac = match Hmac::<Sha256>::new_from_slice(&self.0) {
            Ok(m) => m,
            Err(_) => unreachable!("HMAC takes keys of any length"),
        };
        mac.update(&(key_expr.len() as u32).to_le_bytes());
        mac.update(key_expr.as_bytes());
        mac
    }
}

impl HostKey {
    /// `body` followed by its tag under this key and `key_expr`: the control messages of a
    /// remote host's handover (`crate::join`), which are not `#[repr(C)]`.
    pub fn seal_bytes(&self, key_expr: &str, body: &[u8]) -> Vec<u8> {
        let mut mac = self.keyed(key_expr);
        mac.update(body);
        let tag = mac.finalize().into_bytes();
        let mut out = Vec::with_capacity(body.len() + TAG_LEN);
        out.extend_from_slice(body);
        out.extend_from_slice(&tag[..TAG_LEN]);
        out
    }

    /// The body of what `seal_bytes` made under this key and `key_expr`, or None if the tag
    /// does not verify (compared in constant time).
    pub fn open_bytes<'a>(&self, key_expr: &str, bytes: &'a [u8]) -> Option<&'a [u8]> {
        let split = bytes.len().checked_sub(TAG_LEN)?;
        let (body, tag) = bytes.split_at(split);
        let mut mac = self.keyed(key_expr);
        mac.update(body);
        mac.verify_truncated_left(tag).ok().map(|()| body)
    }

    /// A key derived from this one for `label` (HMAC-SHA-256 of the label): every machine that
    /// holds the fleet key derives the same host keys for a run, and nothing else can.
    pub fn derive(&self, label: &str) -> HostKey {
        let mut mac = self.keyed("ringleader/derive");
        mac.update(label.as_bytes());
        HostKey(mac.finalize().into_bytes().into())
    }

    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

/// The tag's MAC over one message: `keyed` (key and Zenoh key), then the header with its tag
/// zeroed, then the message.
fn mac(keyed: &Hmac<Sha256>, header: &Header, body: &[u8]) -> Hmac<Sha256> {
    let mut mac = keyed.clone();
    let unsigned = Header {
        tag: [0; TAG_LEN],
        ..*header
    };
    mac.update(bytemuck::bytes_of(&unsigned));
    mac.update(body);
    mac
}

impl core::fmt::Debug for HostKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("HostKey(..)")
    }
}

/// Encodes the messages a host sends on one key.
#[derive(Debug, Clone)]
pub struct Sealer {
    host: u16,
    keyed: Keyed,
}

/// A MAC state keyed for one Zenoh key; never printed.
#[derive(Clone)]
struct Keyed(Hmac<Sha256>);

impl core::fmt::Debug for Keyed {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Keyed(..)")
    }
}

impl Sealer {
    /// Messages of host `host` (its index in `[[hosts]]`), tagged with its key, on `key_expr`.
    pub fn new(host: u16, key: HostKey, key_expr: &str) -> Self {
        Sealer {
            host,
            keyed: Keyed(key.keyed(key_expr)),
        }
    }

    pub fn seal<T: Wire>(&self, msg: &T) -> Vec<u8> {
        self.seal_as(msg, Header::of::<T>(self.host))
    }

    /// Appends `msg`, sealed, to `out`: sealed messages one after another make a bundle
    /// (`next_in_bundle` splits it).
    pub fn seal_into<T: Wire>(&self, msg: &T, out: &mut Vec<u8>) {
        self.seal_as_into(msg, Header::of::<T>(self.host), out)
    }

    /// Appends `station/fleet`'s header and entries, sealed, to `out`.
    pub fn seal_fleet_into(
        &self,
        fleet: &FleetHeader,
        entries: &[ProcessEntry],
        out: &mut Vec<u8>,
    ) {
        let mut body = Vec::with_capacity(fleet_len(entries.len()));
        body.extend_from_slice(bytemuck::bytes_of(fleet));
        body.extend_from_slice(bytemuck::cast_slice(entries));
        let mut header = Header {
            magic: MAGIC,
            version: VERSION,
            host: self.host,
            kind: FLEET_KIND,
            _pad: 0,
            len: body.len() as u32,
            tag: [0; TAG_LEN],
        };
        let tag = mac(&self.keyed.0, &header, &body).finalize().into_bytes();
        header.tag.copy_from_slice(&tag[..TAG_LEN]);
        out.extend_from_slice(bytemuck::bytes_of(&header));
        out.extend_from_slice(&body);
    }

    /// `seal` with a header of the caller's: tests forge other versions and hosts with it.
    pub fn seal_as<T: Wire>(&self, msg: &T, header: Header) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + core::mem::size_of::<T>());
        self.seal_as_into(msg, header, &mut out);
        out
    }

    fn seal_as_into<T: Wire>(&self, msg: &T, mut header: Header, out: &mut Vec<u8>) {
        let body = bytemuck::bytes_of(msg);
        let tag = mac(&self.keyed.0, &header, body).finalize().into_bytes();
        header.tag.copy_from_slice(&tag[..TAG_LEN]);
        out.extend_from_slice(bytemuck::bytes_of(&header));
        out.extend_from_slice(body);
    }
}

impl Header {
    /// The untagged header of a `T` from host `host`.
    pub fn of<T: Wire>(host: u16) -> Header {
        Header {
            magic: MAGIC,
            version: VERSION,
            host,
            kind: T::KIND,
            _pad: 0,
            len: core::mem::size_of::<T>() as u32,
            tag: [0; TAG_LEN],
        }
    }
}

/// The first message of a bundle: its header (magic and version checked) and its length, header
/// included. What follows it is the next message. An error means the rest cannot be framed.
pub fn next_in_bundle(bytes: &[u8]) -> Result<(Header, usize), DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Size {
            got: bytes.len(),
            want: HEADER_LEN,
            name: "header",
        });
    }
    let header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_LEN]);
    if header.magic != MAGIC {
        return Err(DecodeError::Magic { got: header.magic });
    }
    if header.version != VERSION {
        return Err(DecodeError::Version {
            got: header.version,
        });
    }
    let total = HEADER_LEN + header.len as usize;
    if total > bytes.len() {
        return Err(DecodeError::Size {
            got: bytes.len(),
            want: total,
            name: "bundled message",
        });
    }
    Ok((header, total))
}

/// Decodes and checks the messages of one key, which only host `origin` may write.
#[derive(Debug, Clone)]
pub struct Opener {
    origin: u16,
    keyed: Keyed,
    robots: usize,
    /// The robot the key is of (`robot/<id>/…`), if any.
    robot: Option<usize>,
}

impl Opener {
    /// Accepts on `key_expr` only what host `origin` tagged with `key`, of a fleet of `robots`
    /// robots, and of robot `robot` when the key names one.
    pub fn new(
        origin: u16,
        key: HostKey,
        key_expr: &str,
        robots: usize,
        robot: Option<usize>,
    ) -> Self {
        Opener {
            origin,
            keyed: Keyed(key.keyed(key_expr)),
            robots,
            robot,
        }
    }

    /// The message in `bytes`, or why it must not be delivered. Checks run from the outside in:
    /// framing and version first (a peer of another version is told as such, whatever its tag
    /// scheme), then the origin, then the content.
    pub fn open<T: Wire>(&self, bytes: &[u8]) -> Result<T, DecodeError> {
        let header = self.header::<T>(bytes)?;
        let body = &bytes[HEADER_LEN..];
        self.verify(&header, body)?;
        let msg: T = bytemuck::pod_read_unaligned(body);
        self.check(&msg)?;
        Ok(msg)
    }

    fn header<T: Wire>(&self, bytes: &[u8]) -> Result<Header, DecodeError> {
        self.header_of(bytes, T::KIND, core::mem::size_of::<T>(), T::NAME)
    }

    /// The header of a message of `kind` whose body is `len` bytes, checked from the outside in.
    fn header_of(
        &self,
        bytes: &[u8],
        kind: u16,
        len: usize,
        name: &'static str,
    ) -> Result<Header, DecodeError> {
        let want = HEADER_LEN + len;
        let size = DecodeError::Size {
            got: bytes.len(),
            want,
            name,
        };
        let Some(head) = bytes.get(..HEADER_LEN) else {
            return Err(size);
        };
        let header: Header = bytemuck::pod_read_unaligned(head);
        if header.magic != MAGIC {
            return Err(DecodeError::Magic { got: header.magic });
        }
        if header.version != VERSION {
            return Err(DecodeError::Version {
                got: header.version,
            });
        }
        if header.kind != kind {
            return Err(DecodeError::Kind {
                got: header.kind,
                want: kind,
                name,
            });
        }
        if bytes.len() != want || header.len as usize != len {
            return Err(size);
        }
        Ok(header)
    }

    /// `station/fleet` as the station published it: its header and one entry per robot and the
    /// tracker (`robots + 1`), each a known liveness.
    pub fn open_fleet(
        &self,
        bytes: &[u8],
    ) -> Result<(FleetHeader, Vec<ProcessEntry>), DecodeError> {
        let entries = self.robots + 1;
        let len = fleet_len(entries);
        let header = self.header_of(bytes, FLEET_KIND, len, "station/fleet")?;
        let body = &bytes[HEADER_LEN..];
        self.verify(&header, body)?;
        let fleet: FleetHeader = bytemuck::pod_read_unaligned(&body[..FLEET_HEADER_LEN]);
        let list: Vec<ProcessEntry> = body[FLEET_HEADER_LEN..]
            .chunks_exact(core::mem::size_of::<ProcessEntry>())
            .map(bytemuck::pod_read_unaligned)
            .collect();
        if let Some(bad) = list.iter().find(|e| e.liveness > u32::from(liveness::LAST)) {
            return Err(DecodeError::Liveness {
                value: bad.liveness,
            });
        }
        Ok((fleet, list))
    }

    /// The origin and the tag of a message whose header has been checked.
    fn verify(&self, header: &Header, body: &[u8]) -> Result<(), DecodeError> {
        if header.host != self.origin {
            return Err(DecodeError::ForeignHost {
                claimed: header.host,
                expected: self.origin,
            });
        }
        if mac(&self.keyed.0, header, body)
            .verify_truncated_left(&header.tag)
            .is_err()
        {
            return Err(DecodeError::Tag {
                expected: self.origin,
            });
        }
        Ok(())
    }

    fn check<T: Wire>(&self, msg: &T) -> Result<(), DecodeError> {
        if !msg.finite() {
            return Err(DecodeError::NonFinite { name: T::NAME });
        }
        if let Some(robot) = msg.robot() {
            if robot as usize >= self.robots {
                return Err(DecodeError::UnknownRobot {
                    robot,
                    robots: self.robots,
                });
            }
            if let Some(expected) = self.robot.filter(|&r| r != robot as usize) {
                return Err(DecodeError::WrongRobot { robot, expected });
            }
        }
        msg.check_fields()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: &str = "ringleader/run/robot/3/cmd";

    fn cmd(robot: u32) -> Command {
        Command {
            frame: 7,
            seq: 8,
            stamp_ns: 9,
            u: [1.5, -2.0],
            robot,
            valid: 1,
            ..Command::default()
        }
    }

    fn pair() -> (Sealer, Opener) {
        let key = HostKey::from_bytes([7; 32]);
        (
            Sealer::new(2, key.clone(), KEY),
            Opener::new(2, key, KEY, 5, Some(3)),
        )
    }

    /// Host 0's sealer and an opener of its messages, in a fleet of `robots`, on `robot`'s key
    /// (None: a key that names no robot).
    fn pair_in(robots: usize, robot: Option<usize>) -> (Sealer, Opener) {
        let key = HostKey::from_bytes([3; 32]);
        (
            Sealer::new(0, key.clone(), "k"),
            Opener::new(0, key, "k", robots, robot),
        )
    }

    #[test]
    fn station_fleet_arrives_equal_and_every_bad_one_is_refused() {
        // 5 robots: 6 entries (robots, then the tracker).
        let (s, o) = pair();
        let header = FleetHeader {
            epoch: 4,
            tick: 900,
        };
        let entries: Vec<ProcessEntry> = (0..6)
            .map(|i| ProcessEntry {
                pid: 100 + i,
                // Every liveness, CUT (the last) too.
                liveness: i % 4,
            })
            .collect();
        let mut good = vec![];
        s.seal_fleet_into(&header, &entries, &mut good);
        assert_eq!(o.open_fleet(&good), Ok((header, entries.clone())));
        // One entry short: the wrong size for this fleet.
        let mut short = vec![];
        s.seal_fleet_into(&header, &entries[..5], &mut short);
        assert!(matches!(
            o.open_fleet(&short),
            Err(DecodeError::Size { .. })
        ));
        // A liveness no process has.
        let mut bad = entries.clone();
        bad[2].liveness = 9;
        let mut odd = vec![];
        s.seal_fleet_into(&header, &bad, &mut odd);
        assert_eq!(o.open_fleet(&odd), Err(DecodeError::Liveness { value: 9 }));
        // Another host's key, or a changed byte: refused as foreign.
        let mut forged = vec![];
        Sealer::new(2, HostKey::from_bytes([8; 32]), KEY).seal_fleet_into(
            &header,
            &entries,
            &mut forged,
        );
        assert_eq!(o.open_fleet(&forged), Err(DecodeError::Tag { expected: 2 }));
        let mut flipped = good.clone();
        flipped[HEADER_LEN] ^= 1;
        assert_eq!(
            o.open_fleet(&flipped),
            Err(DecodeError::Tag { expected: 2 })
        );
        // A command is not a fleet.
        assert!(matches!(
            o.open_fleet(&s.seal(&cmd(3))),
            Err(DecodeError::Kind { .. })
        ));
    }

    #[test]
    fn the_header_has_no_padding_and_a_fixed_size() {
        assert_eq!(HEADER_LEN, 32);
        assert_eq!(core::mem::offset_of!(Header, tag), 16);
    }

    #[test]
    fn a_sealed_message_opens_equal() {
        let (s, o) = pair();
        let bytes = s.seal(&cmd(3));
        assert_eq!(bytes.len(), HEADER_LEN + 136);
        assert_eq!(o.open::<Command>(&bytes), Ok(cmd(3)));
        // Unaligned, as a network buffer may be.
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&bytes);
        assert_eq!(o.open::<Command>(&shifted[1..]), Ok(cmd(3)));
    }

    #[test]
    fn every_kind_of_bad_message_is_its_own_error() {
        let (s, o) = pair();
        let good = s.seal(&cmd(3));
        let size = |e: &DecodeError| matches!(e, DecodeError::Size { .. });
        let open = |b: &[u8]| o.open::<Command>(b).expect_err("refused");
        assert!(size(&open(&good[..good.len() - 1])));
        assert!(size(&open(&good[..10])));
        assert!(size(&open(&[good.as_slice(), &[0]].concat())));
        assert!(matches!(open(&[]), DecodeError::Size { got: 0, .. }));
        // A Pose on a command key.
        let pose = s.seal(&Pose::default());
        assert!(matches!(
            open(&pose),
            DecodeError::Kind {
                got: 1,
                want: 4,
                ..
            }
        ));
        let mut other = Header::of::<Command>(2);
        other.version = VERSION + 1;
        assert_eq!(
            open(&s.seal_as(&cmd(3), other)),
            DecodeError::Version { got: VERSION + 1 }
        );
        let swapped = Header {
            magic: MAGIC.swap_bytes(),
            ..Header::of::<Command>(2)
        };
        assert!(matches!(
            open(&s.seal_as(&cmd(3), swapped)),
            DecodeError::Magic { .. }
        ));
        let nan = Command {
            damping: [0.0, f64::NAN],
            ..cmd(3)
        };
        assert!(matches!(open(&s.seal(&nan)), DecodeError::NonFinite { .. }));
        let inf = Command {
            u: [f64::INFINITY, 0.0],
            ..cmd(3)
        };
        assert!(matches!(open(&s.seal(&inf)), DecodeError::NonFinite { .. }));
        assert_eq!(
            open(&s.seal(&cmd(5))),
            DecodeError::UnknownRobot {
                robot: 5,
                robots: 5
            }
        );
        assert_eq!(
            open(&s.seal(&cmd(4))),
            DecodeError::WrongRobot {
                robot: 4,
                expected: 3
            }
        );
    }

    #[test]
    fn only_the_origin_host_with_its_key_is_accepted() {
        let (_, o) = pair();
        // Another host, honest about who it is.
        let other = Sealer::new(1, HostKey::from_bytes([1; 32]), KEY);
        assert_eq!(
            o.open::<Command>(&other.seal(&cmd(3))),
            Err(DecodeError::ForeignHost {
                claimed: 1,
                expected: 2
            })
        );
        // Another host claiming to be host 2, without host 2's key.
        let liar = Sealer::new(2, HostKey::from_bytes([1; 32]), KEY);
        assert_eq!(
            o.open::<Command>(&liar.seal(&cmd(3))),
            Err(DecodeError::Tag { expected: 2 })
        );
        // Host 2's message replayed onto another key (another run, another robot).
        let (s, _) = pair();
        let elsewhere = Opener::new(
            2,
            HostKey::from_bytes([7; 32]),
            "ringleader/other/robot/3/cmd",
            5,
            Some(3),
        );
        assert_eq!(
            elsewhere.open::<Command>(&s.seal(&cmd(3))),
            Err(DecodeError::Tag { expected: 2 })
        );
        // A flipped bit anywhere in the message.
        let mut bytes = s.seal(&cmd(3));
        bytes[HEADER_LEN + 30] ^= 1;
        assert_eq!(
            o.open::<Command>(&bytes),
            Err(DecodeError::Tag { expected: 2 })
        );
    }

    #[test]
    fn neighbour_views_and_leader_states_are_checked_too() {
        let (s, o) = pair_in(4, Some(2));
        let view = Neighbours {
            robot: 2,
            count: 1,
            ..Neighbours::default()
        };
        assert_eq!(o.open::<Neighbours>(&s.seal(&view)), Ok(view));
        let mut bad = view;
        bad.rel[31][1] = f64::NAN;
        assert!(matches!(
            o.open::<Neighbours>(&s.seal(&bad)),
            Err(DecodeError::NonFinite { .. })
        ));
        let many = Neighbours { count: 33, ..view };
        assert_eq!(
            o.open::<Neighbours>(&s.seal(&many)),
            Err(DecodeError::Count { count: 33 })
        );
        let (_, o) = pair_in(4, None);
        let leader = LeaderState {
            q: [1.0, 2.0],
            valid: 1,
            ..LeaderState::default()
        };
        assert_eq!(o.open::<LeaderState>(&s.seal(&leader)), Ok(leader));
        let bad = LeaderState {
            t_capture: f64::NEG_INFINITY,
            ..leader
        };
        assert!(o.open::<LeaderState>(&s.seal(&bad)).is_err());
    }

    #[test]
    fn a_pose_is_checked_field_by_field_and_dates_the_run() {
        let (s, o) = pair_in(4, Some(2));
        let pose = Pose {
            t_capture: 4.25,
            q: [1.0, -2.0],
            v: [0.5, 0.0],
            robot: 2,
            valid: 1,
            ..Pose::default()
        };
        assert_eq!(o.open::<Pose>(&s.seal(&pose)), Ok(pose));
        assert_eq!(pose.sim_time(), Some(4.25));
        let nan = |p: Pose| {
            matches!(
                o.open::<Pose>(&s.seal(&p)),
                Err(DecodeError::NonFinite { .. })
            )
        };
        assert!(nan(Pose {
            t_capture: f64::NAN,
            ..pose
        }));
        assert!(nan(Pose {
            q: [0.0, f64::INFINITY],
            ..pose
        }));
        assert!(nan(Pose {
            v: [f64::NAN, 0.0],
            ..pose
        }));
        assert_eq!(
            o.open::<Pose>(&s.seal(&Pose { robot: 1, ..pose })),
            Err(DecodeError::WrongRobot {
                robot: 1,
                expected: 2
            })
        );
        assert_eq!(
            o.open::<Pose>(&s.seal(&Pose { robot: 4, ..pose })),
            Err(DecodeError::UnknownRobot {
                robot: 4,
                robots: 4
            })
        );
    }

    #[test]
    fn only_a_pose_carries_the_run_s_time() {
        assert_eq!(cmd(3).sim_time(), None);
        let leader = LeaderState {
            t_capture: 2.0,
            ..LeaderState::default()
        };
        assert_eq!(leader.sim_time(), None);
        assert_eq!(Neighbours::default().sim_time(), None);
    }

    #[test]
    fn a_full_view_opens_and_a_view_on_another_robot_s_key_does_not() {
        let (s, o) = pair_in(40, Some(2));
        let full = Neighbours {
            robot: 2,
            count: MAX_NEIGHBOURS as u32,
            ..Neighbours::default()
        };
        assert_eq!(o.open::<Neighbours>(&s.seal(&full)), Ok(full));
        assert_eq!(
            o.open::<Neighbours>(&s.seal(&Neighbours { robot: 3, ..full })),
            Err(DecodeError::WrongRobot {
                robot: 3,
                expected: 2
            })
        );
    }

    /// Opens `msg` sealed on key `k` by host 0, for a fleet of 4 robots.
    fn reopen<T: Wire + PartialEq>(msg: &T) -> Result<T, DecodeError> {
        let (s, o) = pair_in(4, None);
        o.open::<T>(&s.seal(msg))
    }

    #[test]
    fn a_ring_opens_only_with_a_known_doorbell_source_and_urgency() {
        let ring = |source: u32, urgent| RingNote {
            target: 3,
            source,
            urgent,
            _pad: 0,
        };
        let last = common::doorbell::SOURCES as u32 - 1;
        for ok in [ring(0, 0), ring(last, 1)] {
            assert_eq!(reopen(&ok), Ok(ok));
        }
        for (source, urgent) in [(last + 1, 0), (0, 2), (last + 1, 2)] {
            assert_eq!(
                reopen(&ring(source, urgent)),
                Err(DecodeError::Ring { id: source, urgent })
            );
        }
    }

    #[test]
    fn an_order_or_a_report_with_a_code_this_ringleader_does_not_know_is_refused() {
        use common::messages::{exec_op, process_report};
        let order = ExecOrder {
            op: exec_op::LAST,
            batch: 1,
            ..ExecOrder::default()
        };
        assert_eq!(reopen(&order), Ok(order));
        let code = |name, field, value| DecodeError::Code { name, field, value };
        let op = exec_op::LAST + 1;
        assert_eq!(
            reopen(&ExecOrder { op, ..order }),
            Err(code("ExecOrder", "op", op))
        );
        assert_eq!(
            reopen(&ExecOrder { batch: 2, ..order }),
            Err(code("ExecOrder", "batch", 2))
        );
        let report = ProcessReport {
            kind: process_report::LAST,
            cpu_seconds: 0.5,
            wall_seconds: 2.0,
            ..ProcessReport::default()
        };
        assert_eq!(reopen(&report), Ok(report));
        let kind = process_report::LAST + 1;
        assert_eq!(
            reopen(&ProcessReport { kind, ..report }),
            Err(code("ProcessReport", "kind", kind))
        );
        for bad in [
            ProcessReport {
                cpu_seconds: f64::NAN,
                ..report
            },
            ProcessReport {
                wall_seconds: f64::INFINITY,
                ..report
            },
        ] {
            assert_eq!(
                reopen(&bad),
                Err(DecodeError::NonFinite {
                    name: "ProcessReport"
                })
            );
        }
    }

    #[test]
    fn a_bundle_splits_into_its_messages_in_order() {
        let (s, o) = pair();
        let ring = RingNote {
            target: 5,
            source: 2,
            urgent: 1,
            _pad: 0,
        };
        let mut bundle = vec![];
        s.seal_into(&cmd(3), &mut bundle);
        s.seal_into(&ring, &mut bundle);
        s.seal_into(&cmd(3), &mut bundle);
        let mut rest = bundle.as_slice();
        let mut kinds = vec![];
        while !rest.is_empty() {
            let (header, len) = next_in_bundle(rest).expect("framed");
            assert_eq!(len, HEADER_LEN + header.len as usize);
            match header.kind {
                Command::KIND => assert_eq!(o.open::<Command>(&rest[..len]), Ok(cmd(3))),
                RingNote::KIND => assert_eq!(o.open::<RingNote>(&rest[..len]), Ok(ring)),
                k => panic!("kind {k} was not bundled"),
            }
            kinds.push(header.kind);
            rest = &rest[len..];
        }
        assert_eq!(kinds, [Command::KIND, RingNote::KIND, Command::KIND]);
        let sizes = [136, core::mem::size_of::<RingNote>(), 136];
        assert_eq!(
            bundle.len(),
            sizes.iter().map(|n| HEADER_LEN + n).sum::<usize>()
        );
    }

    #[test]
    fn a_bundle_that_cannot_be_framed_says_why() {
        let empty = Header {
            len: 0,
            ..Header::of::<Command>(2)
        };
        let head = bytemuck::bytes_of(&empty);
        assert_eq!(next_in_bundle(head), Ok((empty, HEADER_LEN)));
        assert_eq!(
            next_in_bundle(&head[..HEADER_LEN - 1]),
            Err(DecodeError::Size {
                got: HEADER_LEN - 1,
                want: HEADER_LEN,
                name: "header"
            })
        );
        let (s, _) = pair();
        let one = s.seal(&cmd(3));
        assert_eq!(next_in_bundle(&one).map(|(_, n)| n), Ok(one.len()));
        let cut = &one[..one.len() - 1];
        assert_eq!(
            next_in_bundle(cut),
            Err(DecodeError::Size {
                got: one.len() - 1,
                want: one.len(),
                name: "bundled message"
            })
        );
        let swapped = Header {
            magic: MAGIC.swap_bytes(),
            ..empty
        };
        assert_eq!(
            next_in_bundle(bytemuck::bytes_of(&swapped)),
            Err(DecodeError::Magic {
                got: MAGIC.swap_bytes()
            })
        );
        let newer = Header {
            version: VERSION + 1,
            ..empty
        };
        assert_eq!(
            next_in_bundle(bytemuck::bytes_of(&newer)),
            Err(DecodeError::Version { got: VERSION + 1 })
        );
    }

    #[test]
    fn a_key_is_never_printed() {
        let key = HostKey::from_bytes([0xab; 32]);
        assert_eq!(format!("{key:?}"), "HostKey(..)");
        let sealer = format!("{:?}", Sealer::new(1, key, "k"));
        assert!(sealer.contains("Keyed(..)"), "{sealer}");
        assert!(
            !sealer.contains("171") && !sealer.contains("ab"),
            "{sealer}"
        );
    }

    #[test]
    fn only_the_messages_of_a_robot_name_one() {
        assert_eq!(LeaderState::default().robot(), None);
        assert_eq!(RingNote::default().robot(), None);
        assert_eq!(Mission::default().robot(), None);
        assert_eq!(ExecOrder::default().robot(), None);
        assert_eq!(ProcessReport::default().robot(), None);
        assert_eq!(cmd(3).robot(), Some(3));
    }

    #[test]
    fn a_mission_with_a_nan_or_an_unknown_curve_is_refused() {
        let (s, o) = pair_in(4, None);
        let m = Mission {
            semi_axes: [200.0, 200.0],
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
            kind: curve_kind::ELLIPSE,
            ..Mission::default()
        };
        assert_eq!(o.open::<Mission>(&s.seal(&m)), Ok(m));
        let nan = Mission {
            omega: f64::NAN,
            ..m
        };
        assert_eq!(
            o.open::<Mission>(&s.seal(&nan)),
            Err(DecodeError::NonFinite { name: "Mission" })
        );
        let unknown = Mission { kind: 2, ..m };
        assert_eq!(
            o.open::<Mission>(&s.seal(&unknown)),
            Err(DecodeError::Code {
                name: "Mission",
                field: "kind",
                value: 2
            })
        );
    }

    #[test]
    fn each_error_adds_to_its_counter() {
        use Dropped::*;
        let cases = [
            (
                DecodeError::Size {
                    got: 0,
                    want: 1,
                    name: "x",
                },
                Size,
            ),
            (
                DecodeError::Kind {
                    got: 0,
                    want: 1,
                    name: "x",
                },
                Size,
            ),
            (DecodeError::Count { count: 40 }, Size),
            (DecodeError::Magic { got: 0 }, Version),
            (DecodeError::Version { got: 0 }, Version),
            (
                DecodeError::ForeignHost {
                    claimed: 0,
                    expected: 1,
                },
                Foreign,
            ),
            (DecodeError::Tag { expected: 1 }, Foreign),
            (DecodeError::NonFinite { name: "x" }, Nan),
            (
                DecodeError::UnknownRobot {
                    robot: 9,
                    robots: 2,
                },
                UnknownRobot,
            ),
            (
                DecodeError::WrongRobot {
                    robot: 1,
                    expected: 2,
                },
                UnknownRobot,
            ),
        ];
        for (e, d) in cases {
            assert_eq!(e.dropped(), d, "{e}");
        }
    }
}
