//! File access for the binaries: task loading with includes, atomic writes.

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

/// Writes `contents` to `path` atomically: a temporary file in the same
/// folder, then a rename, so readers never see a half-written file.
pub(crate) fn write_atomic(path: &Path, contents: &[u8]) -> anyhow::Result<()> {
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, contents).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
    Ok(())
}
