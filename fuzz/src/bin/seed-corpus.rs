//! `seed-corpus write DIR` writes the seed corpus of the `decode` target ([`xneck_fuzz::seeds`]),
//! one file per seed. `seed-corpus check DIR` fails unless DIR holds exactly those files (a
//! protocol change that leaves the committed corpus stale fails CI), each valid seed decodes and
//! each invalid one is refused, and the target's checks pass on all of them.

use std::path::Path;
use std::process::ExitCode;
use xneck_protocol::Packet;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

fn write(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    for seed in xneck_fuzz::seeds() {
        let path = dir.join(seed.name);
        std::fs::write(&path, &seed.bytes).map_err(io(&path))?;
    }
    Ok(())
}

fn check(dir: &Path) -> Result<(), String> {
    let seeds = xneck_fuzz::seeds();
    let mut present = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        present.push(entry.map_err(io(dir))?.file_name().to_string_lossy().into_owned());
    }
    present.sort();
    let mut expected: Vec<String> = seeds.iter().map(|s| s.name.to_owned()).collect();
    expected.sort();
    if present != expected {
        return Err(format!("{} holds {present:?}, the seeds are {expected:?}", dir.display()));
    }
    for seed in seeds {
        let path = dir.join(seed.name);
        if std::fs::read(&path).map_err(io(&path))? != seed.bytes {
            return Err(format!("{} is stale: run `seed-corpus write {}`", path.display(), dir.display()));
        }
        let decoded = Packet::decode(&seed.bytes);
        if decoded.is_ok() != seed.valid {
            return Err(format!("seed {} (valid: {}) decodes to {decoded:?}", seed.name, seed.valid));
        }
        xneck_fuzz::check(&seed.bytes);
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.as_slice() {
        [mode, dir] if mode == "write" => write(Path::new(dir)),
        [mode, dir] if mode == "check" => check(Path::new(dir)),
        _ => Err("usage: seed-corpus write|check DIR".to_owned()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("seed-corpus: {e}");
            ExitCode::FAILURE
        }
    }
}
