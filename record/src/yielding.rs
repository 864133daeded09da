//! The recorder's manners towards the real-time processes on its two cores.
//!
//! On a kernel without forced preemption (this project's VM runs `PREEMPT_NONE`), a woken
//! SCHED_FIFO plant or controller waits until the normal-priority thread on its core enters the
//! kernel or sleeps — measured: a recorder drain of ~160 µs delayed the plant's tick by as much,
//! and 8 % of the 10 kHz ticks missed their deadline. So the recorder gives the core up after
//! every sample and writes files in pieces of at most [`PIECE`] bytes, giving it up between them.

use std::io::{self, Seek, SeekFrom, Write};

/// Largest single `write` to a file: a few µs in the kernel.
pub const PIECE: usize = 16 * 1024;

/// Lets a waiting real-time thread have the core (a no-op when none is runnable).
pub fn give_way() {
    std::thread::yield_now();
}

/// A file writer whose every `write` is at most [`PIECE`] bytes, each followed by [`give_way`].
#[derive(Debug)]
pub struct InPieces<W: Write>(pub W);

impl<W: Write> Write for InPieces<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let written = self.0.write(&buf[..buf.len().min(PIECE)])?;
        give_way();
        Ok(written)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// MCAP seeks back to patch its header and summary offsets.
impl<W: Write + Seek> Seek for InPieces<W> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.0.seek(pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_writes_arrive_whole_in_pieces() {
        #[derive(Default)]
        struct Counting {
            bytes: Vec<u8>,
            largest: usize,
        }
        impl Write for Counting {
            fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
                self.largest = self.largest.max(buf.len());
                self.bytes.extend_from_slice(buf);
                Ok(buf.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let data: Vec<u8> = (0..100_000u32).map(|i| i as u8).collect();
        let mut out = InPieces(Counting::default());
        out.write_all(&data).unwrap();
        assert_eq!(out.0.bytes, data);
        assert_eq!(out.0.largest, PIECE);
    }
}
