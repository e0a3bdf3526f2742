//! Linux CPU lists (`0-3,5,7-9`), as in `/sys/devices/system/cpu/online`,
//! `/proc/irq/N/smp_affinity_list` and the `isolcpus=` / `nohz_full=` boot parameters.

use std::collections::BTreeSet;
use std::fmt;

/// A set of CPU numbers.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CpuSet(BTreeSet<u32>);

/// Why a CPU list did not parse.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CpuListError(String);

impl fmt::Display for CpuListError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CpuListError {}

/// CPUs above this are refused: no Linux build has more (`NR_CPUS` is at most 8192), and a
/// typo such as `0-4000000000` must not allocate a set of billions.
const MAX_CPU: u32 = 8191;

impl CpuSet {
    /// Parses a CPU list: comma-separated CPUs and ranges (`a-b`), and the kernel's group form
    /// `a-b:u/g` (of each group of `g` CPUs from `a`, the first `u`). Empty text (or the
    /// kernel's `(null)` for an unset `nohz_full`) is the empty set.
    pub fn parse(text: &str) -> Result<Self, CpuListError> {
        let text = text.trim();
        let mut set = BTreeSet::new();
        if text.is_empty() || text == "(null)" {
            return Ok(Self(set));
        }
        for part in text.split(',') {
            let part = part.trim();
            let (range, groups) = match part.split_once(':') {
                Some((r, g)) => (r, Some(group_form(g, text)?)),
                None => (part, None),
            };
            let (lo, hi) = match range.split_once('-') {
                Some((a, b)) => (cpu_number(a, text)?, cpu_number(b, text)?),
                None => {
                    let n = cpu_number(range, text)?;
                    (n, n)
                }
            };
            if lo > hi {
                return Err(CpuListError(format!(
                    "CPU list {text:?}: range {lo}-{hi} runs backwards"
                )));
            }
            match groups {
                None => set.extend(lo..=hi),
                Some((used, size)) => set.extend((lo..=hi).filter(|c| (c - lo) % size < used)),
            }
        }
        Ok(Self(set))
    }

    /// The set of the given CPUs.
    pub fn from_cpus(cpus: impl IntoIterator<Item = u32>) -> Self {
        Self(cpus.into_iter().collect())
    }

    /// Whether `cpu` is in the set.
    pub fn contains(&self, cpu: u32) -> bool {
        self.0.contains(&cpu)
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The number of CPUs in the set.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// The highest CPU, if any.
    pub fn last(&self) -> Option<u32> {
        self.0.last().copied()
    }

    /// The CPUs in ascending order.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.0.iter().copied()
    }

    /// The set without `cpu`.
    pub fn without(&self, cpu: u32) -> Self {
        let mut s = self.0.clone();
        s.remove(&cpu);
        Self(s)
    }
}

/// Formats the set in the kernel's compact form (`0-2,5`), empty for the empty set.
impl fmt::Display for CpuSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        let mut iter = self.0.iter().copied().peekable();
        while let Some(lo) = iter.next() {
            let mut hi = lo;
            while iter.peek() == Some(&(hi + 1)) {
                hi += 1;
                iter.next();
            }
            if !first {
                f.write_str(",")?;
            }
            first = false;
            if hi == lo {
                write!(f, "{lo}")?;
            } else {
                write!(f, "{lo}-{hi}")?;
            }
        }
        Ok(())
    }
}

/// The `u/g` of `a-b:u/g`: `u` used CPUs of each group of `g` (1 ≤ u ≤ g).
fn group_form(s: &str, whole: &str) -> Result<(u32, u32), CpuListError> {
    let bad = || {
        CpuListError(format!(
            "CPU list {whole:?}: {s:?} is not a used/group-size pair"
        ))
    };
    let (u, g) = s.split_once('/').ok_or_else(bad)?;
    let (u, g): (u32, u32) = (
        u.trim().parse().map_err(|_| bad())?,
        g.trim().parse().map_err(|_| bad())?,
    );
    if u == 0 || g == 0 || u > g {
        return Err(bad());
    }
    Ok((u, g))
}

fn cpu_number(s: &str, whole: &str) -> Result<u32, CpuListError> {
    let n: u32 = s
        .trim()
        .parse()
        .map_err(|_| CpuListError(format!("CPU list {whole:?}: {s:?} is not a CPU number")))?;
    if n > MAX_CPU {
        return Err(CpuListError(format!(
            "CPU list {whole:?}: CPU {n} is above {MAX_CPU}"
        )));
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::CpuSet;

    #[test]
    fn parses_and_formats_ranges() {
        let s = CpuSet::parse("0-2,5,7-8\n").unwrap();
        assert_eq!(s.iter().collect::<Vec<_>>(), vec![0, 1, 2, 5, 7, 8]);
        assert_eq!(s.to_string(), "0-2,5,7-8");
        assert_eq!(s.without(1).to_string(), "0,2,5,7-8");
    }

    #[test]
    fn empty_and_null_are_empty() {
        assert!(CpuSet::parse("").unwrap().is_empty());
        assert!(CpuSet::parse("(null)\n").unwrap().is_empty());
    }

    #[test]
    fn refuses_garbage() {
        assert!(CpuSet::parse("a-b").is_err());
        assert!(CpuSet::parse("3-1").is_err());
        assert!(CpuSet::parse("0-4000000000").is_err());
    }

    #[test]
    fn group_form_takes_the_first_of_each_group() {
        assert_eq!(CpuSet::parse("0-7:2/4").unwrap().to_string(), "0-1,4-5");
        assert!(CpuSet::parse("0-7:5/4").is_err());
    }
}
