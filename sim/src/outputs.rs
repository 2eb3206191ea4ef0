//! An output folder never swallows an input: `ehs run`, `ehs sweep` and `ehs sweep-merge`
//! clear and write fixed file names in their `--out` folder (`timeseries.csv`, `runs.csv`, …),
//! so a scenario file or a reference CSV stored there under one of those names would be removed
//! or overwritten. Each command checks its inputs against what it writes before it touches the
//! folder (same path, symlink or hard link: [`rowcsv::same_file`]).

use std::path::{Path, PathBuf};

/// Refuses when one of `inputs` is a file the command would write or remove in `dir`:
/// `writes(name)` tells whether the command writes (or clears) `dir/name` (a path relative to
/// `dir`, e.g. `worst/run-00003.toml`). `what` names the command's option (`--out`).
pub fn refuse_inputs_in(
    dir: &Path,
    inputs: &[PathBuf],
    writes: impl Fn(&Path) -> bool,
    what: &str,
) -> Result<(), String> {
    let inputs: Vec<&PathBuf> = inputs.iter().filter(|p| p.is_file()).collect();
    if inputs.is_empty() || !dir.is_dir() {
        return Ok(());
    }
    let refuse = |input: &Path, rel: &Path| {
        Err(format!(
            "{what} {}: {} is an input of this command and {} would overwrite or remove it there; \
             choose another {what} folder (or move the input)",
            dir.display(),
            input.display(),
            rel.display()
        ))
    };
    // By name: the input's canonical path inside the canonical folder.
    if let Ok(cdir) = std::fs::canonicalize(dir) {
        for input in &inputs {
            if let Ok(c) = std::fs::canonicalize(input)
                && let Ok(rel) = c.strip_prefix(&cdir)
                && writes(rel)
            {
                return refuse(input, rel);
            }
        }
    }
    // By identity: a hard link to an input under an output's name.
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(dir.join(&rel)) else { continue };
        for e in entries.flatten() {
            let r = rel.join(e.file_name());
            let path = dir.join(&r);
            if path.is_dir() && rel.as_os_str().is_empty() {
                // One level down (`worst/`), no deeper: the commands write nothing deeper.
                stack.push(r);
            } else if writes(&r)
                && let Some(input) = inputs.iter().find(|i| rowcsv::same_file(&path, i))
            {
                return refuse(input, &r);
            }
        }
    }
    Ok(())
}

/// Whether `out` is one of `dirs` (same folder by path, symlink or identity).
pub fn is_one_of(out: &Path, dirs: &[PathBuf]) -> Option<PathBuf> {
    dirs.iter().find(|d| rowcsv::same_file(out, d)).cloned()
}

/// Refuses an `--out` that exists and is not a folder (a file given by mistake), before any
/// work: `create_dir_all` would fail only after the run, with "File exists".
pub fn check_folder(dir: &Path) -> Result<(), String> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => {
            Err(format!("--out {}: is a file, not a folder: give a folder for the outputs", dir.display()))
        }
        _ => Ok(()),
    }
}
