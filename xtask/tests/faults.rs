//! `cargo xtask experiment` survives being killed and finds damaged cells:
//! killed with SIGKILL at ten moments of one run and resumed each time, it
//! ends with the same outputs as a run never interrupted; a truncated and an
//! altered cell file are computed again, with a warning, to the same numbers.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The smoke config with absolute task paths and results in `dir/out`.
fn config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("configs/smoke.toml")).unwrap();
    let tasks = workspace().join("configs/tasks");
    // More runs than the smoke test's, so that ten kills fall inside one experiment.
    let text = text.replace("\"tasks/", &format!("\"{}/", tasks.display())).replace("runs = 3\n", "runs = 12\n");
    std::fs::create_dir_all(dir).unwrap();
    let cfg = dir.join("smoke.toml");
    std::fs::write(&cfg, format!("results = {:?}\n{text}", dir.join("out"))).unwrap();
    cfg
}

fn xtask(cfg: &Path, fresh: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xtask"));
    c.arg("experiment").arg(cfg).args(["--threads", "2"]).stdout(Stdio::null()).stderr(Stdio::piped());
    if fresh {
        c.arg("--fresh");
    }
    c
}

/// The outputs that must not depend on interruptions (the manifest holds
/// timings, so it is left out).
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let out = dir.join("out");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".csv") || n.ends_with(".svg"))
        .collect();
    names.sort();
    names.into_iter().map(|n| (n.clone(), std::fs::read(out.join(&n)).unwrap())).collect()
}

#[test]
fn killed_and_resumed_runs_end_with_the_same_outputs() {
    let base = std::env::temp_dir().join(format!("xtask-faults-{}", std::process::id()));
    let clean = base.join("clean");
    let cfg = config(&clean);
    // The length of a whole run: the shorter of two (the first may pay for
    // a cold start).
    let mut whole = Duration::MAX;
    for _ in 0..2 {
        let started = Instant::now();
        assert!(xtask(&cfg, true).status().unwrap().success());
        whole = whole.min(started.elapsed());
    }
    let want = outputs(&clean);
    assert!(want.len() >= 5, "{:?}", want.iter().map(|w| &w.0).collect::<Vec<_>>());

    let killed = base.join("killed");
    let cfg = config(&killed);
    // Ten kills, each a tenth of a whole run after its start: each resumed
    // run gets a little further, so the kills fall at ten moments of one run.
    let mut interrupted = 0;
    for _ in 0..10 {
        let mut child = xtask(&cfg, false).spawn().unwrap();
        std::thread::sleep(whole.mul_f64(0.1));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            interrupted += 1;
        }
        child.wait().unwrap();
    }
    assert!(interrupted >= 8, "only {interrupted} of 10 runs were still going when killed (a whole run: {whole:?})");
    let o = xtask(&cfg, false).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(outputs(&killed), want, "outputs after ten kills");
    // No temporary file is left beside the outputs or the cells.
    for d in [killed.join("out"), killed.join("out/cells")] {
        for e in std::fs::read_dir(&d).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(n.ends_with(".json") || n.ends_with(".csv") || n.ends_with(".svg") || n == "cells", "{n}");
        }
    }

    // A truncated cell and an altered one: warned about, computed again.
    let cells = killed.join("out/cells");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&cells).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let text = std::fs::read_to_string(&files[0]).unwrap();
    std::fs::write(&files[0], &text[..text.len() / 3]).unwrap();
    let text = std::fs::read_to_string(&files[1]).unwrap();
    let pos = text.find("\"errors\": ").unwrap() + 10;
    let mut bytes = text.into_bytes();
    bytes[pos] = if bytes[pos] == b'9' { b'8' } else { b'9' };
    std::fs::write(&files[1], bytes).unwrap();
    let o = xtask(&cfg, false).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("not a whole cell file") && err.contains("checksum does not match"), "{err}");
    assert!(err.contains("2 cells") || err.matches("computing the cell again").count() == 2, "{err}");
    assert_eq!(outputs(&killed), want, "outputs after damaged cells");
    // Another build (here the same executable with a byte more) computes
    // every cell again, and says so.
    let other = base.join("xtask-other");
    let mut bytes = std::fs::read(env!("CARGO_BIN_EXE_xtask")).unwrap();
    bytes.push(0);
    std::fs::write(&other, bytes).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&other, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let o = Command::new(&other).arg("experiment").arg(&cfg).args(["--threads", "2"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("were computed by another build of xtask") && err.contains("(0 reused)"), "{err}");
    assert_eq!(outputs(&killed), want, "outputs of another build");
    let _ = std::fs::remove_dir_all(&base);
    assert!(whole < Duration::from_secs(60));
}
