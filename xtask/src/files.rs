//! File access for the binaries: task loading with includes, atomic writes.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use htm::{HtmError, Loc, Task};

/// Loads a task file and everything it includes (paths relative to the
/// including file).
pub(crate) fn load_task(path: &Path) -> anyhow::Result<Task> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read task file {}", path.display()))?;
    let origin = path.display().to_string();
    let task = htm::load(&text, &origin, |inc, from| {
        let base = Path::new(from).parent().map(Path::to_path_buf).unwrap_or_default();
        let p: PathBuf = base.join(inc);
        match std::fs::read_to_string(&p) {
            Ok(t) => Ok((t, p.display().to_string())),
            Err(e) => Err(HtmError::Parse {
                loc: Loc { origin: from.to_owned(), line: 1, col: 1 },
                message: format!("cannot read included file {}: {e}", p.display()),
            }),
        }
    })?;
    Ok(task)
}

/// Writes `contents` to `path` atomically and durably (`atomic-write-file`):
/// a temporary file in the same folder, synced to disk, renamed, and the
/// folder synced, so neither a crash nor a power loss leaves a half-written
/// file under the final name.
pub(crate) fn write_atomic(path: &Path, contents: &[u8]) -> anyhow::Result<()> {
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut file =
        atomic_write_file::AtomicWriteFile::open(path).with_context(|| format!("cannot create {}", path.display()))?;
    file.write_all(contents).with_context(|| format!("cannot write {}", path.display()))?;
    file.commit().with_context(|| format!("cannot write {}", path.display()))
}

/// FNV-1a, 64 bit: a fingerprint of bytes (configurations, cell contents).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// Removes, from `dir`, the temporary files that [`write_atomic`] leaves when
/// the process is killed in the middle of a commit (`.NAME.XXXXXX` beside an
/// output `NAME` ending in `.json`, `.csv` or `.svg`); returns how many.
pub(crate) fn remove_leftover_temporaries(dir: &Path) -> anyhow::Result<usize> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Ok(0) };
    let mut removed = 0;
    for e in entries {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        let ours = name.strip_prefix('.').and_then(|n| n.rsplit_once('.')).is_some_and(|(base, suffix)| {
            suffix.len() == 6
                && suffix.bytes().all(|b| b.is_ascii_alphanumeric())
                && [".json", ".csv", ".svg"].iter().any(|x| base.ends_with(x))
        });
        if ours && e.file_type()?.is_file() {
            std::fs::remove_file(e.path()).with_context(|| format!("cannot remove {}", e.path().display()))?;
            removed += 1;
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_leftover_temporaries_are_removed() {
        let dir = std::env::temp_dir().join(format!("xtask-leftovers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let keep = ["runs.csv", ".hidden", ".runs.csv", ".runs.csv.abc", ".notes.txt.a1b2c3", "x.json.a1b2c3"];
        let gone = [".runs.csv.a1B2c3", ".run000_K0016.json.zzzzzz", ".figure_chair.svg.000000"];
        for n in keep.iter().chain(&gone) {
            std::fs::write(dir.join(n), "x").unwrap();
        }
        assert_eq!(remove_leftover_temporaries(&dir).unwrap(), gone.len());
        for n in keep {
            assert!(dir.join(n).exists(), "{n} was removed");
        }
        for n in gone {
            assert!(!dir.join(n).exists(), "{n} was kept");
        }
        assert_eq!(remove_leftover_temporaries(&dir.join("missing")).unwrap(), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
