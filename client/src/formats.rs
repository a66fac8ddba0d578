//! `stirl datasets import FOLDER`: a Minari or imitation dataset folder is read by the
//! Python client's converter (`python -m stirl.formats`, client-py/src/stirl/formats.py),
//! which writes the `.npz` the server imports (docs/configuration.md, "Datasets").

use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The variable naming the Python that runs the converter; `python3` when unset.
pub const PYTHON_VAR: &str = "STIRL_PYTHON";

/// The converter's `.npz`, in a fresh temp folder that is removed when this is dropped.
/// Its file name is the one the import goes under, made by `stirl.formats.upload_name`.
#[derive(Debug)]
pub struct Converted {
    dir: PathBuf,
    pub path: PathBuf,
    /// The converter's line about what it read (format, episodes, horizon, width, padding).
    pub summary: String,
}

impl Converted {
    /// The file name the import goes under.
    pub fn file_name(&self) -> String {
        self.path.file_name().and_then(|f| f.to_str()).unwrap_or_default().to_string()
    }
}

impl Drop for Converted {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `$STIRL_PYTHON`, or `python3`.
pub fn python() -> String {
    std::env::var(PYTHON_VAR).ok().filter(|p| !p.is_empty()).unwrap_or_else(|| "python3".into())
}

fn needs_the_client(dir: &Path, python: &str, why: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{} is a Minari/imitation dataset folder; reading it needs the Python client: pip install './client-py[minari]' (or [imitation]), or set {PYTHON_VAR} to a Python that has it ({python}: {why})",
        dir.display()
    )
}

/// Runs `PYTHON -m stirl.formats DIR --out TMPDIR [--horizon T]` and hands back the
/// file it wrote there. The converter's own refusal (a truncated short episode, NaN, an
/// unknown layout, a missing library) comes back as the error, as it printed it.
pub fn convert_folder(python: &str, dir: &Path, horizon: Option<u32>) -> anyhow::Result<Converted> {
    let out = std::env::temp_dir().join(format!("stirl-import-{}-{}", std::process::id(), uuid::Uuid::new_v4().simple()));
    std::fs::create_dir(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut converted = Converted { dir: out, path: PathBuf::new(), summary: String::new() };
    let mut cmd = Command::new(python);
    cmd.arg("-m").arg("stirl.formats").arg(dir).arg("--out").arg(&converted.dir);
    if let Some(t) = horizon {
        cmd.arg("--horizon").arg(t.to_string());
    }
    let output = cmd.output().map_err(|e| needs_the_client(dir, python, &format!("cannot run it: {e}")))?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        // `python -m` says `No module named stirl.formats` (or `... 'stirl'`) when the
        // package is not installed in that interpreter.
        if stderr.contains("No module named stirl") || stderr.contains("No module named 'stirl") {
            return Err(needs_the_client(dir, python, "it cannot import stirl.formats"));
        }
        let message = stderr.trim();
        let message = message.strip_prefix("error: ").unwrap_or(message);
        anyhow::ensure!(!message.is_empty(), "`{python} -m stirl.formats {}` failed ({})", dir.display(), output.status);
        anyhow::bail!("{message}");
    }
    converted.summary = String::from_utf8_lossy(&output.stdout).trim().to_string();
    let written = std::fs::read_dir(&converted.dir)?.filter_map(Result::ok).map(|e| e.path()).find(|p| p.extension().is_some_and(|x| x == "npz"));
    converted.path = written.with_context(|| format!("`{python} -m stirl.formats` wrote no .npz into {}", converted.dir.display()))?;
    Ok(converted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_python_that_cannot_be_started_is_named_with_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let err = convert_folder("/nonexistent/python3", dir.path(), None).unwrap_err().to_string();
        let want = format!(
            "{} is a Minari/imitation dataset folder; reading it needs the Python client: pip install './client-py[minari]' (or [imitation]), or set STIRL_PYTHON to a Python that has it (/nonexistent/python3: cannot run it: ",
            dir.path().display()
        );
        assert!(err.starts_with(&want), "{err}");
    }
}
