//! Cell files (`results/<name>/cells/*.json`): one finished cell each, with
//! a checksum of its result, so that a resumed experiment reuses only cells
//! that were written whole and are unchanged.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::run::CellResult;
use crate::files::{fnv1a, write_atomic};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    /// FNV-1a (64 bit, hex) of the compact JSON of `result`.
    checksum: String,
    result: CellResult,
}

/// What a cell file holds.
pub(crate) enum Loaded {
    /// No file: the cell was never finished.
    Missing,
    /// A file that cannot be a whole cell (unreadable, truncated, altered, or
    /// of an older format): recompute it, and say why.
    Corrupt(String),
    Cell(CellResult),
}

fn checksum(r: &CellResult) -> anyhow::Result<String> {
    Ok(format!("{:016x}", fnv1a(serde_json::to_string(r)?.as_bytes())))
}

/// Writes one cell durably.
pub(crate) fn save(path: &Path, result: &CellResult) -> anyhow::Result<()> {
    let file = File { checksum: checksum(result)?, result: result.clone() };
    write_atomic(path, serde_json::to_string_pretty(&file)?.as_bytes())
}

/// Reads one cell file.
pub(crate) fn load(path: &Path) -> Loaded {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Loaded::Missing,
        Err(e) => return Loaded::Corrupt(format!("cannot read it: {e}")),
    };
    let file: File = match serde_json::from_str(&text) {
        Ok(f) => f,
        Err(e) => return Loaded::Corrupt(format!("not a whole cell file: {e}")),
    };
    match checksum(&file.result) {
        Ok(c) if c == file.checksum => Loaded::Cell(file.result),
        _ => Loaded::Corrupt("its checksum does not match its contents".to_owned()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell() -> CellResult {
        serde_json::from_str(
            r#"{"fingerprint": 7, "run": 2, "states": 16, "task_hmm": false, "log_likelihood": -1234.5,
                "em_iterations": 12, "em_stop": "converged", "log_space_sequences": 0, "seconds": 0.25,
                "scores": [{"test_task": "chair", "predictor": "hmm", "demos": 3, "errors": 1.75}]}"#,
        )
        .unwrap()
    }

    #[test]
    fn a_cell_survives_only_whole_and_unchanged() {
        let dir = std::env::temp_dir().join(format!("xtask-cells-{}", std::process::id()));
        let path = dir.join("c.json");
        assert!(matches!(load(&path), Loaded::Missing));
        save(&path, &cell()).unwrap();
        assert!(matches!(load(&path), Loaded::Cell(c) if c == cell()));
        let text = std::fs::read_to_string(&path).unwrap();
        let corrupt = |t: &str, why: &str| {
            std::fs::write(&path, t).unwrap();
            match load(&path) {
                Loaded::Corrupt(m) => assert!(m.contains(why), "{m}"),
                _ => panic!("{t:?} was taken for a cell"),
            }
        };
        corrupt(&text[..text.len() / 2], "not a whole cell file");
        corrupt("", "not a whole cell file");
        // A changed digit still parses, but its checksum does not match.
        assert!(text.contains("1.75"));
        corrupt(&text.replace("1.75", "1.25"), "checksum does not match");
        // The format before checksums.
        corrupt(&serde_json::to_string(&cell()).unwrap(), "not a whole cell file");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
