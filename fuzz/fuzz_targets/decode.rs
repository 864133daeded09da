//! AFL++ target: every input goes through [`xneck_fuzz::check`], whose failed assertion or any
//! panic aborts the process, which AFL records as a crash.

fn main() {
    afl::fuzz!(|data: &[u8]| xneck_fuzz::check(data));
}
