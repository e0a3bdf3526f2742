//! Finding and loading the ONNX Runtime shared library (`ort` with `load-dynamic`).
//!
//! Search order: `ORT_DYLIB_PATH`; then the project-local Python environment that
//! `tools/setup.sh` creates (`.venv/lib/python3*/site-packages/onnxruntime/capi/`), looked for
//! in the executable's directory and its parents (the project's own `.venv`), then in the
//! current directory and its parents. A `.venv` found on the way is used only when it, the
//! library's folder and the library belong to this user (or root) and are not writable by
//! everyone: a library another local user planted in a `.venv` of a shared, world-writable folder
//! (the system's temp folder) is never loaded. A missing or incompatible library gives
//! [`RuntimeError`] whose message names the fix.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The command that installs the library into the project.
pub const SETUP_HINT: &str = "run `bash tools/setup.sh` in the project (it installs the onnxruntime wheel into .venv), or set ORT_DYLIB_PATH to a libonnxruntime.so.1.31 or newer";

/// The library could not be found or loaded.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RuntimeError {
    /// Nothing found where the library is looked for.
    #[error(
        "ONNX Runtime library not found (looked in ORT_DYLIB_PATH and .venv of the current and executable's directories and their parents); {SETUP_HINT}"
    )]
    NotFound,
    /// Found but it did not load (wrong file, wrong version).
    #[error("ONNX Runtime library at {path} could not be loaded: {reason}; {SETUP_HINT}")]
    Load {
        /// The file tried.
        path: PathBuf,
        /// What the loader said.
        reason: String,
    },
}

/// A loaded ONNX Runtime: where it came from and the process-wide environment sessions are
/// built under (kept alive here, since ONNX Runtime holds it only weakly).
pub struct Runtime {
    /// The library file loaded.
    pub path: PathBuf,
    /// The environment every session of this process uses.
    pub env: ort::environment::Environment,
}

static LOADED: OnceLock<Result<Runtime, RuntimeError>> = OnceLock::new();

/// Loads ONNX Runtime once per process. Later calls return the first call's result.
pub fn init() -> Result<&'static Runtime, RuntimeError> {
    LOADED
        .get_or_init(|| find_library().and_then(load))
        .as_ref()
        .map_err(Clone::clone)
}

/// A session over an in-memory ONNX model with `intra_threads` intra-op threads (and one
/// inter-op thread), loading the runtime first if needed.
pub fn session_from_memory(
    bytes: &[u8],
    intra_threads: usize,
) -> anyhow::Result<ort::session::Session> {
    let rt = init()?;
    let e = |e: ort::Error<ort::session::builder::SessionBuilder>| {
        anyhow::anyhow!("ONNX Runtime session options: {e}")
    };
    let session = ort::session::Session::builder(&rt.env)?
        .with_intra_threads(intra_threads.max(1))
        .map_err(e)?
        .with_inter_threads(1)
        .map_err(e)?
        .commit_from_memory(bytes)?;
    Ok(session)
}

fn load(path: PathBuf) -> Result<Runtime, RuntimeError> {
    if !path.is_file() {
        return Err(RuntimeError::Load {
            path,
            reason: "no such file".into(),
        });
    }
    let builder = ort::init_from(&path).map_err(|e| RuntimeError::Load {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let env = builder
        .with_name("flowcorrect")
        .build()
        .map_err(|e| RuntimeError::Load {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    Ok(Runtime { path, env })
}

/// Where the library would be loaded from, without loading it.
pub fn find_library() -> Result<PathBuf, RuntimeError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    roots
        .iter()
        .find_map(|r| in_venv(&r.join(".venv")))
        .ok_or(RuntimeError::NotFound)
}

/// The newest `libonnxruntime.so.1.*` inside a Python environment, if any.
fn in_venv(venv: &Path) -> Option<PathBuf> {
    let lib = venv.join("lib");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .filter_map(|e| std::fs::read_dir(e.path().join("site-packages/onnxruntime/capi")).ok())
        .flatten()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("libonnxruntime.so.1."))
        })
        .collect();
    found.sort();
    let lib = found.pop()?;
    let capi = lib.parent()?;
    [venv, capi, lib.as_path()]
        .iter()
        .all(|p| trusted(p))
        .then_some(lib)
}

/// Whether `path` belongs to this user or root and not everyone may write it (group write is
/// allowed: a umask of 002 gives it to the user's own group).
fn trusted(path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    let Ok(m) = std::fs::metadata(path) else {
        return false;
    };
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    (m.uid() == me || m.uid() == 0) && m.mode() & 0o002 == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A `.venv` holding a (fake) library, as `tools/setup.sh` lays it out.
    fn venv(root: &Path) -> PathBuf {
        let capi = root.join(".venv/lib/python3.12/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join("libonnxruntime.so.1.31.0"), b"not a library").unwrap();
        capi
    }

    #[test]
    fn a_venv_others_may_write_is_not_searched() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().to_path_buf();
        let capi = venv(&root);
        let set = |p: &Path, mode| {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap()
        };
        set(&capi, 0o755);
        assert_eq!(
            in_venv(&root.join(".venv")),
            Some(capi.join("libonnxruntime.so.1.31.0"))
        );
        // World-writable: anyone could have swapped the library.
        set(&capi, 0o777);
        assert_eq!(in_venv(&root.join(".venv")), None);
        set(&capi, 0o755);
        set(&root.join(".venv"), 0o757);
        assert_eq!(in_venv(&root.join(".venv")), None);
        set(&root.join(".venv"), 0o775);
        assert!(
            in_venv(&root.join(".venv")).is_some(),
            "group write (umask 002) is fine"
        );
        // Another user's .venv (only root can make one here).
        // SAFETY: geteuid(2) has no preconditions.
        if unsafe { libc::geteuid() } == 0 {
            let c =
                std::ffi::CString::new(root.join(".venv").as_os_str().as_encoded_bytes()).unwrap();
            // SAFETY: `c` is a valid NUL-terminated path for the duration of the call.
            assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
            assert_eq!(in_venv(&root.join(".venv")), None);
        }
    }
}
