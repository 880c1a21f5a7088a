//! Output files of the examples: checked before the solve (so a typo costs nothing) and written
//! after it with a fallback (so a finished solve is never thrown away).

use std::path::{Path, PathBuf};

/// The folder a file `path` lands in (`.` for a bare name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Whether a file can be created in `folder`: creates and removes a probe file.
fn probe(folder: &Path, flag: &str) -> Result<(), String> {
    let name = format!(".fiat-probe-{}", std::process::id());
    let path = folder.join(name);
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(&path)
        .map_err(|e| format!("{flag}: cannot write into {}: {e}", folder.display()))?;
    std::fs::remove_file(&path).ok();
    Ok(())
}

/// Refuses an output file (given by `flag`) whose folder does not exist or cannot be written,
/// or that names a folder.
pub fn check_file(path: &Path, flag: &str) -> Result<(), String> {
    if path.is_dir() {
        return Err(format!(
            "{flag}: {} is a folder, not a file",
            path.display()
        ));
    }
    let folder = folder_of(path);
    if !folder.is_dir() {
        return Err(format!(
            "{flag}: the folder {} does not exist",
            folder.display()
        ));
    }
    probe(folder, flag)
}

/// Creates an output folder (given by `flag`) if missing, and refuses one that cannot be
/// written.
pub fn check_folder(path: &Path, flag: &str) -> Result<(), String> {
    std::fs::create_dir_all(path).map_err(|e| format!("{flag}: {}: {e}", path.display()))?;
    probe(path, flag)
}

/// Where a file that could not be written at `path` goes instead: the temporary folder, under
/// a name that says which run and which file.
pub fn fallback_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    std::env::temp_dir().join(format!("fiat-{}-{name}", std::process::id()))
}

/// Writes with `write` at `path`; if that fails, at [`fallback_for`] `path`. `Err` says what
/// failed and where the file is now (or that both writes failed).
pub fn write_or_fallback<E: std::fmt::Display>(
    path: &Path,
    write: impl Fn(&Path) -> Result<(), E>,
) -> Result<(), String> {
    let Err(first) = write(path) else {
        return Ok(());
    };
    let fallback = fallback_for(path);
    match write(&fallback) {
        Ok(()) => Err(format!(
            "could not write {} ({first}); wrote it to {} instead",
            path.display(),
            fallback.display()
        )),
        Err(second) => Err(format!(
            "could not write {} ({first}), nor the fallback {} ({second})",
            path.display(),
            fallback.display()
        )),
    }
}
