//! A TCP relay on loopback between two gateways that delays the link and can cut it: the
//! impairments `tc netem` gives a veth pair, for kernels without `sch_netem` (like this
//! project's VM). Bytes read from one side are written to the other `delay` later; during a
//! cut nothing is written either way and what was read meanwhile is held, then delivered when
//! the cut ends — as TCP delivers through a 100 % loss burst once it retransmits. A delayed
//! chunk crosses two threads; they run as netem does in the kernel's softirq, above every
//! thread of the run (SCHED_FIFO 60, where granted) and on timers to the microsecond, so that
//! the delay is what the relay was given, not that plus a wake-up on a busy host.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The relay's settings, shared by its threads.
#[derive(Debug)]
struct Link {
    delay: Duration,
    /// While `Some(t)` and before `t`, nothing crosses.
    cut_until: Mutex<Option<Instant>>,
    stopped: AtomicBool,
}

/// A running relay; stops (closing every connection) on drop.
#[derive(Debug)]
pub struct Relay {
    /// The endpoint to connect to instead of the target, e.g. `tcp/127.0.0.1:40123`.
    pub endpoint: String,
    address: SocketAddr,
    link: Arc<Link>,
}

impl Relay {
    /// Listens on a free loopback port and relays every connection to `target` with `delay`
    /// each way.
    pub fn start(target: SocketAddr, delay: Duration) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("a loopback port for the relay");
        let address = listener.local_addr().unwrap();
        let link = Arc::new(Link { delay, cut_until: Mutex::new(None), stopped: AtomicBool::new(false) });
        let accepting = Arc::clone(&link);
        std::thread::spawn(move || {
            for client in listener.incoming() {
                if accepting.stopped.load(Ordering::Relaxed) {
                    break;
                }
                let Ok(client) = client else { continue };
                let Ok(server) = TcpStream::connect(target) else { continue };
                // As Zenoh's own sockets: Nagle would hold the small messages back.
                let _ = (client.set_nodelay(true), server.set_nodelay(true));
                for (from, to) in [(&client, &server), (&server, &client)] {
                    pump(from.try_clone().unwrap(), to.try_clone().unwrap(), Arc::clone(&accepting));
                }
            }
        });
        Self { endpoint: format!("tcp/{address}"), address, link }
    }

    /// Cuts the link for `length` from now: bytes wait on this side until it ends.
    pub fn cut(&self, length: Duration) {
        *self.link.cut_until.lock().unwrap() = Some(Instant::now() + length);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.link.stopped.store(true, Ordering::Relaxed);
        // Wakes the accepting thread so that it sees the stop.
        let _ = TcpStream::connect(self.address);
    }
}

/// Copies `from` to `to`: one thread reads; with no delay, no cut and nothing queued it writes
/// at once (a relay adds no hop of its own then), else it queues the chunk with its read time for
/// a second thread that writes it at that time plus the delay, and not during a cut.
fn pump(mut from: TcpStream, to: TcpStream, link: Arc<Link>) {
    let (queue, chunks): (Sender<(Instant, Vec<u8>)>, Receiver<_>) = channel();
    let queued = Arc::new(AtomicUsize::new(0));
    let (mut direct, mut delayed) = (to.try_clone().unwrap(), to);
    let (reading, reader_queued) = (Arc::clone(&link), Arc::clone(&queued));
    std::thread::spawn(move || {
        like_the_kernel();
        let mut buffer = vec![0u8; 64 * 1024];
        while !reading.stopped.load(Ordering::Relaxed) {
            let n = match from.read(&mut buffer) {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            let cut = reading.cut_until.lock().unwrap().is_some_and(|end| Instant::now() < end);
            if reading.delay.is_zero() && !cut && reader_queued.load(Ordering::Acquire) == 0 {
                if direct.write_all(&buffer[..n]).is_err() {
                    break;
                }
                continue;
            }
            reader_queued.fetch_add(1, Ordering::AcqRel);
            if queue.send((Instant::now(), buffer[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        like_the_kernel();
        for (read_at, bytes) in chunks {
            let mut due = read_at + link.delay;
            loop {
                if let Some(end) = *link.cut_until.lock().unwrap() {
                    due = due.max(end);
                }
                let now = Instant::now();
                if now >= due {
                    break;
                }
                std::thread::sleep((due - now).min(Duration::from_millis(5)));
            }
            if link.stopped.load(Ordering::Relaxed) || delayed.write_all(&bytes).is_err() {
                break;
            }
            queued.fetch_sub(1, Ordering::AcqRel);
        }
        let _ = delayed.shutdown(Shutdown::Both);
    });
}

/// The calling thread's scheduling as netem's: above the run's threads, timers to the µs.
fn like_the_kernel() {
    xneck_runtime::realtime::precise_timers();
    let above_the_run =
        xneck_runtime::realtime::RealtimeOptions { fifo_priority: Some(60), ..Default::default() };
    let _ = xneck_runtime::realtime::apply_own(&above_the_run);
}
