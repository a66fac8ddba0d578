//! `stirl datasets import FOLDER`: a Minari or imitation dataset folder is read by the
//! Python client's converter (`python -m stirl.formats`, client-py/src/stirl/formats.py),
//! which writes the `.npz` the server imports (docs/configuration.md, "Datasets").

use std::path::{Path, PathBuf};
use std::process::Command;

/// The variable naming the Python that runs the converter; `python3` when unset.
pub const PYTHON_VAR: &str = "STIRL_PYTHON";

/// The converter's `.npz`, in the temp folder; removed when this is dropped.
#[derive(Debug)]
pub struct Converted {
    pub path: PathBuf,
    /// The converter's line about what it read (format, episodes, horizon, width, padding).
    pub summary: String,
}

impl Drop for Converted {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// `$STIRL_PYTHON`, or `python3`.
pub fn python() -> String {
    std::env::var(PYTHON_VAR).ok().filter(|p| !p.is_empty()).unwrap_or_else(|| "python3".into())
}

/// The file name the import goes under: the folder's name (its parent's for a Minari
/// `data` folder) with `.npz`, as `stirl.formats.upload_name` makes it.
pub fn upload_name(dir: &Path) -> String {
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    let name = |p: &Path| p.file_name().and_then(|f| f.to_str()).unwrap_or("dataset").to_string();
    let own = name(&dir);
    if own == "data" && dir.join("metadata.json").is_file() {
        if let Some(parent) = dir.parent() {
            return format!("{}.npz", name(parent));
        }
    }
    format!("{own}.npz")
}

fn needs_the_client(dir: &Path, python: &str, why: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{} is a Minari/imitation dataset folder; reading it needs the Python client: pip install './client-py[minari]' (or [imitation]), or set {PYTHON_VAR} to a Python that has it ({python}: {why})",
        dir.display()
    )
}

/// Runs `PYTHON -m stirl.formats DIR --out TMP [--horizon T]` and hands back the file
/// it wrote. The converter's own refusal (a truncated short episode, NaN, an unknown
/// layout, a missing library) comes back as the error, as it printed it.
pub fn convert_folder(python: &str, dir: &Path, horizon: Option<u32>) -> anyhow::Result<Converted> {
    let out = std::env::temp_dir().join(format!("stirl-import-{}-{}.npz", std::process::id(), uuid::Uuid::new_v4().simple()));
    let mut converted = Converted { path: out, summary: String::new() };
    let mut cmd = Command::new(python);
    cmd.arg("-m").arg("stirl.formats").arg(dir).arg("--out").arg(&converted.path);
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

    #[test]
    fn the_upload_name_is_the_dataset_folder_s() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("pendulum-v0").join("data");
        std::fs::create_dir_all(&data).unwrap();
        assert_eq!(upload_name(&data), "data.npz", "a `data` folder without Minari's metadata.json is itself");
        std::fs::write(data.join("metadata.json"), r#"{"data_format": "hdf5"}"#).unwrap();
        assert_eq!(upload_name(&data), "pendulum-v0.npz");
        assert_eq!(upload_name(&dir.path().join("pendulum-v0")), "pendulum-v0.npz");
    }
}
