//! Writing a package folder atomically: everything to a temporary sibling, flushed to disk,
//! then swapped into place in one step, so the package's path always holds a whole package.

use super::{FileEntry, PackageError, sha256_hex};
use crate::kill_point::kill_point;
use std::path::Path;

/// Writes a package folder atomically: files and manifest go to a temporary sibling folder,
/// each file and the folder are flushed to disk, and the folder then takes `dir`'s place. An
/// older package there is swapped out in one step (`renameat2` with `RENAME_EXCHANGE`), so the
/// path always holds a whole package, the old one or the new one; where the file system cannot
/// exchange, it is moved aside first. `files` are (name, bytes); the manifest is produced by
/// `manifest(hash_of)` where `hash_of(name)` gives each file's entry. Returns the sha256 of the
/// manifest written.
pub fn write_package(
    dir: &Path,
    manifest_name: &str,
    files: &[(&str, &[u8])],
    manifest: impl FnOnce(&dyn Fn(&str) -> FileEntry) -> String,
) -> Result<String, PackageError> {
    write_sealed_package(dir, manifest_name, files, manifest, None)
}

/// A file made from the manifest's bytes (a signature over them): its name and contents.
pub type Seal<'a> = &'a dyn Fn(&[u8]) -> (String, Vec<u8>);

/// [`write_package`], with `seal`'s file written beside the manifest inside the same atomic
/// replacement, so the package never appears without it.
pub fn write_sealed_package(
    dir: &Path,
    manifest_name: &str,
    files: &[(&str, &[u8])],
    manifest: impl FnOnce(&dyn Fn(&str) -> FileEntry) -> String,
    seal: Option<Seal<'_>>,
) -> Result<String, PackageError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PackageError::Io { path, source }
    };
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let stem = format!(
        ".{}.tmp-",
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "package".into())
    );
    remove_dead_writers_folders(parent, &stem);
    let tmp = parent.join(format!("{stem}{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    for (name, bytes) in files {
        write_synced(&tmp.join(name), bytes).map_err(io(&tmp.join(name)))?;
    }
    kill_point("package:files");
    let entry = |name: &str| FileEntry {
        file: name.to_owned(),
        sha256: files
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, b)| sha256_hex(b))
            .unwrap_or_default(),
    };
    let text = manifest(&entry);
    write_synced(&tmp.join(manifest_name), text.as_bytes())
        .map_err(io(&tmp.join(manifest_name)))?;
    kill_point("package:manifest");
    if let Some(seal) = seal {
        let (name, bytes) = seal(text.as_bytes());
        write_synced(&tmp.join(&name), &bytes).map_err(io(&tmp.join(&name)))?;
    }
    kill_point("package:seal");
    sync_dir(&tmp).map_err(io(&tmp))?;
    kill_point("package:synced");
    if dir.exists() {
        match exchange(&tmp, dir) {
            // `tmp` now holds the old package.
            Ok(()) => {
                kill_point("package:swapped");
                let _ = std::fs::remove_dir_all(&tmp);
            }
            Err(_) => {
                let old = parent.join(format!(".old-{}", std::process::id()));
                let _ = std::fs::remove_dir_all(&old);
                std::fs::rename(dir, &old).map_err(io(dir))?;
                std::fs::rename(&tmp, dir).map_err(io(dir))?;
                let _ = std::fs::remove_dir_all(&old);
            }
        }
    } else {
        std::fs::rename(&tmp, dir).map_err(io(dir))?;
        kill_point("package:swapped");
    }
    sync_dir(parent).map_err(io(parent))?;
    kill_point("package:done");
    Ok(sha256_hex(text.as_bytes()))
}

/// Removes the temporary folders `<parent>/<stem><pid>` of writers that are no longer running
/// (a writer killed midway leaves one behind; a running writer's folder is left alone).
fn remove_dead_writers_folders(parent: &Path, stem: &str) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix(stem))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Writes `bytes` to a new file at `path` and flushes it to disk.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// Flushes a folder's entries to disk.
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Swaps the two paths in one step (Linux `renameat2` with `RENAME_EXCHANGE`).
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::other("path with a NUL byte"))
    };
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths that live across the call; AT_FDCWD makes
    // them relative to the working directory, as `std::fs::rename` does.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    #[test]
    fn a_replaced_package_is_never_missing() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().to_path_buf();
        let dir = root.join("adapter");
        let write = |k: u32| {
            let body = format!("version {k}");
            write_package(&dir, "m.toml", &[("data.bin", body.as_bytes())], |e| {
                format!("{k} {}", e("data.bin").sha256)
            })
            .unwrap()
        };
        write(0);
        let (stop, missing, seen) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicU64::new(0)),
        );
        let reader = {
            let (stop, missing, seen, dir) =
                (stop.clone(), missing.clone(), seen.clone(), dir.clone());
            std::thread::Builder::new()
                .name("package-reader".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        for f in ["m.toml", "data.bin"] {
                            seen.fetch_add(1, Ordering::Relaxed);
                            if !dir.join(f).is_file() {
                                missing.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                })
                .expect("spawn package-reader thread")
        };
        for k in 1..=30 {
            write(k);
        }
        stop.store(true, Ordering::Relaxed);
        reader.join().unwrap();
        assert!(seen.load(Ordering::Relaxed) > 0);
        assert_eq!(
            missing.load(Ordering::Relaxed),
            0,
            "the path held no package"
        );
        assert!(
            std::fs::read_to_string(dir.join("m.toml"))
                .unwrap()
                .starts_with("30 ")
        );
        // Nothing left beside it.
        let left: Vec<_> = std::fs::read_dir(&root).unwrap().collect();
        assert_eq!(left.len(), 1, "{left:?}");
    }
}
