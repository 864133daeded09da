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
}

/// What a link saw, for the bridge's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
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

/// Waits until `socket` has a datagram or `timeout` passed; false on time-out or a signal.
pub fn wait_readable(socket: &UdpSocket, timeout: Duration) -> std::io::Result<bool> {
    let mut fds = [PollFd::new(socket.as_fd(), PollFlags::POLLIN)];
    match ppoll(&mut fds, Some(timeout.into()), None) {
        Ok(n) => Ok(n > 0),
        Err(nix::errno::Errno::EINTR) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// Receives one datagram without waiting: `Ok(None)` when none is there. A refused datagram
/// (ICMP from an earlier send) is not an error on a connectionless link.
pub fn try_recv(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<Option<(usize, SocketAddr)>> {
    loop {
        match socket.recv_from(buf) {
            Ok(got) => return Ok(Some(got)),
            Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
            Err(e) if matches!(e.kind(), ErrorKind::Interrupted | ErrorKind::ConnectionRefused) => continue,
            Err(e) => return Err(e),
        }
    }
}

/// Bytes read per datagram: more than the largest packet, so an oversized one shows as too long
/// instead of being cut to a plausible size.
const RECEIVE_BYTES: usize = MAX_PACKET_BYTES + 64;

/// [`DeviceLink`] over UDP: accepts datagrams only from the device's address.
#[derive(Debug)]
pub struct UdpLink {
    socket: UdpSocket,
    device: SocketAddr,
    counters: LinkCounters,
    receive: [u8; RECEIVE_BYTES],
    send: [u8; MAX_PACKET_BYTES],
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
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            device,
            counters: LinkCounters::default(),
            receive: [0; RECEIVE_BYTES],
            send: [0; MAX_PACKET_BYTES],
            hello_seq: 0,
            clock: Instant::now(),
        })
    }

    /// The bound local address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    fn transmit(&mut self, packet: &Packet) -> Result<(), LinkError> {
        let n = packet.encode(&mut self.send);
        match self.socket.send_to(&self.send[..n], self.device) {
            Ok(_) => self.counters.packets_sent += 1,
            // Loss-like conditions: a full buffer, a refused port. The watchdogs cover them.
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::ConnectionRefused | ErrorKind::Interrupted
                ) || e.raw_os_error() == Some(nix::libc::ENOBUFS) =>
            {
                self.counters.send_errors += 1
            }
            Err(e) => return Err(e.into()),
        }
        Ok(())
    }

    fn stamp_ns(&self) -> u64 {
        self.clock.elapsed().as_nanos() as u64
    }

    /// One datagram already received: the state in it, if it is a valid one from the device.
    fn sort(&mut self, len: usize, from: SocketAddr) -> Option<DeviceState> {
        if from != self.device {
            self.counters.foreign_packets += 1;
            return None;
        }
        self.counters.packets_received += 1;
        match Packet::decode(&self.receive[..len]) {
            Ok(Packet { seq, stamp_ns, payload: Payload::State(state) }) => {
                Some(DeviceState { seq, device_time_ns: stamp_ns, state })
            }
            Ok(Packet { payload: Payload::Hello(HelloPayload { role: Role::Device, .. }), .. }) => {
                self.counters.hellos_received += 1;
                None
            }
            Ok(_) => {
                self.counters.unexpected_messages += 1;
                None
            }
            Err(e) => {
                self.counters.decode_errors.count(e);
                None
            }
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
            while let Some((len, from)) = try_recv(&self.socket, &mut self.receive)? {
                if let Some(state) = self.sort(len, from) {
                    return Ok(Some(state));
                }
            }
            let now = Instant::now();
            if now >= deadline || !wait_readable(&self.socket, deadline - now)? {
                return Ok(None);
            }
        }
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}
