//! Is the kernel PREEMPT_RT, and if not, how preemptible is it?

use super::{first_line, param, value};
use crate::facts::{Facts, paths};
use crate::finding::Finding;

const CHECK: &str = "kernel";

/// How to get a PREEMPT_RT kernel.
const INSTALL_RT: &str = "install and boot a PREEMPT_RT kernel: Debian `apt install \
    linux-image-rt-amd64` (arm64: linux-image-rt-arm64), Ubuntu `pro attach` then `pro enable \
    realtime-kernel` (Ubuntu Pro), Fedora/RHEL the `kernel-rt` package; or build mainline \
    >= 6.12 with CONFIG_PREEMPT_RT=y";

/// PREEMPT_RT when `/sys/kernel/realtime` is `1` or `uname -v` (or `/proc/version`) says
/// `PREEMPT_RT`; otherwise a warning that names the preemption model in force (a
/// PREEMPT_DYNAMIC kernel in `full` mode is better than `voluntary`, still not real-time) and
/// what to install.
pub fn kernel(f: &Facts) -> Finding {
    let k = &f.kernel;
    let release = value(&k.release).unwrap_or("this kernel").to_owned();
    if value(&k.realtime) == Some("1") {
        return Finding::ok(
            CHECK,
            format!("{release}: PREEMPT_RT ({} = 1)", paths::REALTIME),
        );
    }
    let banner = match (&k.version, &k.proc_version) {
        (Ok(v), _) => (paths::KERNEL_VERSION, first_line(v).to_owned()),
        (Err(_), Ok(v)) => (paths::PROC_VERSION, first_line(v).to_owned()),
        (Err(a), Err(b)) => {
            let realtime = match &k.realtime {
                Ok(v) => format!("{} = {}", paths::REALTIME, first_line(v)),
                Err(e) => e.describe(),
            };
            return Finding::unknown(
                CHECK,
                format!("{realtime}; {}; {}", a.describe(), b.describe()),
            );
        }
    };
    let (source, banner) = banner;
    if is_rt_banner(&banner) {
        return Finding::ok(CHECK, format!("{release}: PREEMPT_RT ({source}: {banner})"));
    }
    let realtime_note = match &k.realtime {
        Ok(v) => format!("{} = {}", paths::REALTIME, first_line(v)),
        Err(e) if e.not_found => format!("no {}", paths::REALTIME),
        Err(e) => e.describe(),
    };
    let model = preemption_model(f, &banner);
    let found = format!(
        "{release} is not PREEMPT_RT ({source}: {banner}; {realtime_note}); {}",
        model.text
    );
    let advice = if model.suggest_full {
        format!("{INSTALL_RT}. Until then boot with preempt=full")
    } else {
        INSTALL_RT.to_owned()
    };
    Finding::warn(CHECK, found, advice)
}

/// Whether a `uname -v` banner names PREEMPT_RT (`PREEMPT_RT`, or `PREEMPT RT` on kernels
/// before 5.x).
fn is_rt_banner(banner: &str) -> bool {
    let words: Vec<&str> = banner.split_whitespace().collect();
    words.contains(&"PREEMPT_RT") || words.windows(2).any(|w| w == ["PREEMPT", "RT"])
}

struct Model {
    text: String,
    /// Whether `preempt=full` would improve on the mode in force.
    suggest_full: bool,
}

/// The preemption model of a non-RT kernel: a full-preemption build, or PREEMPT_DYNAMIC and
/// its mode (debugfs, else `preempt=` on the command line, else unknown).
fn preemption_model(f: &Facts, banner: &str) -> Model {
    let words: Vec<&str> = banner.split_whitespace().collect();
    if words.contains(&"PREEMPT_DYNAMIC") {
        let debugfs = value(&f.kernel.preempt_mode).and_then(selected_mode);
        let cmdline = f
            .cmdline
            .as_ref()
            .ok()
            .and_then(|c| param(c, "preempt"))
            .map(str::to_owned);
        let (mode, from) = match (debugfs, cmdline) {
            (Some(m), _) => (Some(m), paths::PREEMPT_MODE.to_owned()),
            (None, Some(m)) => (Some(m), format!("preempt= in {}", paths::CMDLINE)),
            (None, None) => (None, String::new()),
        };
        return match mode.as_deref() {
            Some("full") => Model {
                text: format!(
                    "PREEMPT_DYNAMIC in full mode ({from}): a partial improvement, most kernel \
                     code is preemptible but IRQ handlers and spinlocked sections are not"
                ),
                suggest_full: false,
            },
            Some(m) => Model {
                text: format!("PREEMPT_DYNAMIC in {m} mode ({from})"),
                suggest_full: true,
            },
            None => Model {
                text: format!(
                    "PREEMPT_DYNAMIC, mode not known (no preempt= in {} and {} unreadable: \
                     the build's default, often voluntary)",
                    paths::CMDLINE,
                    paths::PREEMPT_MODE
                ),
                suggest_full: true,
            },
        };
    }
    if words.contains(&"PREEMPT") {
        return Model {
            text: "full preemption (PREEMPT): a partial improvement, IRQ handlers and \
                   spinlocked sections are still not preemptible"
                .to_owned(),
            suggest_full: false,
        };
    }
    Model {
        text: "no forced preemption (voluntary or none)".to_owned(),
        suggest_full: false,
    }
}

/// The mode in parentheses of `none voluntary (full) lazy`.
fn selected_mode(text: &str) -> Option<String> {
    let start = text.find('(')?;
    let end = text[start..].find(')')? + start;
    Some(text[start + 1..end].to_owned())
}
