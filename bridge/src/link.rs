//! The bridge's view of a device: the [`DeviceLink`] trait, and its UDP implementation
//! ([`UdpLink`]) speaking [`crate::protocol`].
//!
//! A bridge to other drives (CAN, EtherCAT, serial) implements [`DeviceLink`] for its bus and
//! reuses [`crate::bridge::run`]: sequence checks, command validation, slew limit, watchdog,
//! iceoryx2 ports and the report stay as they are (`docs/bridge-protocol.md`).

use crate::protocol::{
    CommandPayload, DecodeCounters, HelloPayload, MAX_PACKET_BYTES, Packet, Payload, Role, StatePayload,
};
use nix::poll::{PollFd, PollFlags, ppoll};
use serde::Serialize;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

/// One state from the device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceState {
    /// The device's tick number (a re-sent state keeps it).
    pub seq: u64,
    /// Device time of the sample (ns from the device's start).
    pub device_time_ns: u64,
    /// Joint angles, rates, tensions, flags.
    pub state: StatePayload,
}

/// One command to the device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceCommand {
    /// The bridge's command number (+1 per new command; a retransmission keeps it).
    pub seq: u64,
    /// Answered state, tensions, flags.
    pub command: CommandPayload,
}

/// A link that failed for good (a socket error other than a lost or refused datagram).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The operating system refused.
    #[error("device link: {0}")]
    Io(#[from] std::io::Error),
    /// A device on the bus reported a hardware fault (a Dynamixel's Alert bit, its Hardware
    /// Error Status decoded); the link has applied the safe tensions and turned the torque off.
    #[error(
        "device link: device {id} reports {cause} (hardware error status {status:#04x}); safe tensions applied, torque off"
    )]
    Fault {
        /// The device's bus id.
        id: u8,
        /// The decoded cause.
        cause: DeviceFault,
        /// The raw status register.
        status: u8,
    },
}

/// Why a device on a bus stopped itself (a servo's hardware error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceFault {
    /// Electrical shock (or insufficient power).
    ElectricalShock,
    /// Overheating.
    Overheating,
    /// A persistent load past the maximum output.
    Overload,
    /// Input voltage out of range.
    InputVoltage,
    /// The motor's encoder failed.
    MotorEncoder,
    /// A fault the status register names with no known bit.
    Unknown,
}

impl std::fmt::Display for DeviceFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::ElectricalShock => "electrical shock",
            Self::Overheating => "overheating",
            Self::Overload => "overload",
            Self::InputVoltage => "input voltage",
            Self::MotorEncoder => "motor encoder",
            Self::Unknown => "an unknown hardware error",
        })
    }
}

/// What a link saw, for the bridge's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct LinkCounters {
    /// Datagrams (frames) received from the device, valid or not.
    pub packets_received: u64,
    /// Datagrams sent to the device.
    pub packets_sent: u64,
    /// Datagrams from any other source: dropped unread.
    pub foreign_packets: u64,
    /// Datagrams from the device that failed to decode, per kind.
    pub decode_errors: DecodeCounters,
    /// Valid packets of a type a device does not send (a command).
    pub unexpected_messages: u64,
    /// Hellos from the device (accepted, nothing to do).
    pub hellos_received: u64,
    /// Sends the operating system refused (counted, the watchdog covers the loss).
    pub send_errors: u64,
}

/// What the bridge needs from a device, whatever the bus.
pub trait DeviceLink {
    /// Sends `command`. A datagram the bus drops is not an error (count it); only a broken link is.
    fn send_command(&mut self, command: &DeviceCommand) -> Result<(), LinkError>;
    /// Tells the device the host is there and ready for state 0; sent until the first state comes.
    fn send_hello(&mut self, joints: u8, period_us: u32) -> Result<(), LinkError>;
    /// The next valid state from the device, waiting at most `timeout` (zero: only what has
    /// already arrived). Invalid or foreign frames are counted and skipped.
    fn poll_state(&mut self, timeout: Duration) -> Result<Option<DeviceState>, LinkError>;
    /// Counters so far.
    fn counters(&self) -> LinkCounters;
}

/// Bytes read per datagram: more than the largest packet, so an oversized one shows as too long
/// instead of being cut to a plausible size.
pub(crate) const RECEIVE_BYTES: usize = MAX_PACKET_BYTES + 64;

/// A non-blocking UDP socket talking to one peer, either end of the protocol: datagrams from
/// anyone else are counted and dropped, lost or refused sends are counted, not errors.
#[derive(Debug)]
pub(crate) struct PeerSocket {
    socket: UdpSocket,
    peer: SocketAddr,
    inbox: [u8; RECEIVE_BYTES],
    /// Encoding space for the next datagram sent.
    pub(crate) outbox: [u8; MAX_PACKET_BYTES],
    /// Datagrams sent.
    pub(crate) sent: u64,
    /// Datagrams from anyone but the peer.
    pub(crate) foreign: u64,
    /// Sends the operating system refused.
    pub(crate) send_errors: u64,
}

impl PeerSocket {
    /// Uses `socket` (already bound), made non-blocking, to talk to `peer`.
    pub(crate) fn new(socket: UdpSocket, peer: SocketAddr) -> std::io::Result<Self> {
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            peer,
            inbox: [0; RECEIVE_BYTES],
            outbox: [0; MAX_PACKET_BYTES],
            sent: 0,
            foreign: 0,
            send_errors: 0,
        })
    }

    /// Encodes `packet` into the outbox; its length.
    pub(crate) fn encode(&mut self, packet: &Packet) -> usize {
        packet.encode(&mut self.outbox)
    }

    /// Sends the first `n` bytes of the outbox to the peer. Loss-like conditions (a full buffer,
    /// a refused port) are counted: the watchdogs cover them.
    pub(crate) fn send_outbox(&mut self, n: usize) -> std::io::Result<()> {
        match self.socket.send_to(&self.outbox[..n], self.peer) {
            Ok(_) => self.sent += 1,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::ConnectionRefused | ErrorKind::Interrupted
                ) || e.raw_os_error() == Some(nix::libc::ENOBUFS) =>
            {
                self.send_errors += 1
            }
            Err(e) => return Err(e),
        }
        Ok(())
    }

    /// The next datagram from the peer without waiting (`None`: none is there). A refused
    /// datagram (ICMP from an earlier send) is not an error on a connectionless link.
    pub(crate) fn try_receive(&mut self) -> std::io::Result<Option<&[u8]>> {
        loop {
            match self.socket.recv_from(&mut self.inbox) {
                Ok((n, from)) if from == self.peer => return Ok(Some(&self.inbox[..n])),
                Ok(_) => self.foreign += 1,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) if matches!(e.kind(), ErrorKind::Interrupted | ErrorKind::ConnectionRefused) => {}
                Err(e) => return Err(e),
            }
        }
    }

    /// Waits until a datagram is there or `timeout` passed; false on time-out or a signal.
    pub(crate) fn wait_readable(&self, timeout: Duration) -> std::io::Result<bool> {
        let mut fds = [PollFd::new(self.socket.as_fd(), PollFlags::POLLIN)];
        match ppoll(&mut fds, Some(timeout.into()), None) {
            Ok(n) => Ok(n > 0),
            Err(nix::errno::Errno::EINTR) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }

    /// The bound local address.
    pub(crate) fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

/// [`DeviceLink`] over UDP: accepts datagrams only from the device's address.
#[derive(Debug)]
pub struct UdpLink {
    socket: PeerSocket,
    counters: LinkCounters,
    hello_seq: u64,
    clock: Instant,
}

impl UdpLink {
    /// Binds `local` and talks to `device`.
    pub fn bind(local: SocketAddr, device: SocketAddr) -> std::io::Result<Self> {
        Self::from_socket(UdpSocket::bind(local)?, device)
    }

    /// Uses an already bound socket (tests bind port 0 first to learn the port).
    pub fn from_socket(socket: UdpSocket, device: SocketAddr) -> std::io::Result<Self> {
        Ok(Self {
            socket: PeerSocket::new(socket, device)?,
            counters: LinkCounters::default(),
            hello_seq: 0,
            clock: Instant::now(),
        })
    }

    /// The bound local address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    fn transmit(&mut self, packet: &Packet) -> Result<(), LinkError> {
        let n = self.socket.encode(packet);
        Ok(self.socket.send_outbox(n)?)
    }

    fn stamp_ns(&self) -> u64 {
        self.clock.elapsed().as_nanos() as u64
    }
}

/// One datagram from the device: the state in it, if it is a valid one; the rest counted.
fn sort(datagram: &[u8], counters: &mut LinkCounters) -> Option<DeviceState> {
    counters.packets_received += 1;
    match Packet::decode(datagram) {
        Ok(Packet { seq, stamp_ns, payload: Payload::State(state) }) => {
            Some(DeviceState { seq, device_time_ns: stamp_ns, state })
        }
        Ok(Packet { payload: Payload::Hello(HelloPayload { role: Role::Device, .. }), .. }) => {
            counters.hellos_received += 1;
            None
        }
        Ok(_) => {
            counters.unexpected_messages += 1;
            None
        }
        Err(e) => {
            counters.decode_errors.count(e);
            None
        }
    }
}

impl DeviceLink for UdpLink {
    fn send_command(&mut self, command: &DeviceCommand) -> Result<(), LinkError> {
        let packet = Packet {
            seq: command.seq,
            stamp_ns: self.stamp_ns(),
            payload: Payload::Command(command.command),
        };
        self.transmit(&packet)
    }

    fn send_hello(&mut self, joints: u8, period_us: u32) -> Result<(), LinkError> {
        let packet = Packet {
            seq: self.hello_seq,
            stamp_ns: self.stamp_ns(),
            payload: Payload::Hello(HelloPayload { role: Role::Host, joints, period_us }),
        };
        self.hello_seq += 1;
        self.transmit(&packet)
    }

    fn poll_state(&mut self, timeout: Duration) -> Result<Option<DeviceState>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(datagram) = self.socket.try_receive()? {
                if let Some(state) = sort(datagram, &mut self.counters) {
                    return Ok(Some(state));
                }
            }
            let now = Instant::now();
            if now >= deadline || !self.socket.wait_readable(deadline - now)? {
                return Ok(None);
            }
        }
    }

    fn counters(&self) -> LinkCounters {
        LinkCounters {
            packets_sent: self.socket.sent,
            foreign_packets: self.socket.foreign,
            send_errors: self.socket.send_errors,
            ..self.counters
        }
    }
}
