//! Kill points: named places in the writing of a package where a fault test kills the process,
//! to show that a writer killed anywhere leaves a whole package (the old one or the new one)
//! and never a partial one. With the `kill-points` feature (test builds), a process whose
//! environment has `FLOWCORRECT_KILL_AT=<name>` sends itself SIGKILL when it reaches the point
//! `name`; without the feature, [`kill_point`] does nothing.

/// The environment variable naming the point to die at.
pub const KILL_AT_ENV: &str = "FLOWCORRECT_KILL_AT";

/// The points of [`crate::package::write::write_sealed_package`], in the order it reaches
/// them: every file written, the manifest written, the seal written, the temporary folder
/// flushed, the folder swapped into place (the old package not yet removed), done.
pub const PACKAGE_POINTS: [&str; 6] = [
    "package:files",
    "package:manifest",
    "package:seal",
    "package:synced",
    "package:swapped",
    "package:done",
];

/// Kills the process (SIGKILL) here when this is the point `FLOWCORRECT_KILL_AT` names and the
/// `kill-points` feature is on.
pub fn kill_point(name: &str) {
    #[cfg(feature = "kill-points")]
    if std::env::var_os(KILL_AT_ENV).is_some_and(|v| v == name) {
        // SAFETY: raise(2) has no memory-safety preconditions.
        unsafe {
            libc::raise(libc::SIGKILL);
        }
    }
    #[cfg(not(feature = "kill-points"))]
    let _ = name;
}
