//! What machine a benchmark ran on: the CPU's model, and the SIMD level the binary was built for and the CPU has.
//!
//! The episode speed depends on both: a binary built with `-C target-cpu=native` on an
//! AVX-512 machine uses instructions (and 32 vector registers) that an AVX2 build has not,
//! so a figure means little without them.
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// `model name` from /proc/cpuinfo ("unknown" where there is none).
    pub cpu_model: String,
    pub cores: usize,
    /// The x86-64 level (`x86-64-v2`, `-v3`, `-v4`) the binary was compiled for.
    pub simd_built: &'static str,
    /// The features of [`FEATURES`] the binary was compiled to use.
    pub simd_built_features: Vec<&'static str>,
    /// The level the CPU supports, detected at run time.
    pub simd_cpu: &'static str,
    pub simd_cpu_features: Vec<&'static str>,
}

/// Expands to the list of features, the ones compiled in and the ones the CPU has.
macro_rules! features {
    ($($f:tt),* $(,)?) => {
        /// The SIMD features the benchmarks report, from SSE4.2 to AVX-512.
        pub const FEATURES: &[&str] = &[$($f),*];

        fn built_features() -> Vec<&'static str> {
            let mut v = Vec::new();
            $(if cfg!(target_feature = $f) { v.push($f); })*
            v
        }

        #[cfg(target_arch = "x86_64")]
        fn cpu_features() -> Vec<&'static str> {
            let mut v = Vec::new();
            $(if std::arch::is_x86_feature_detected!($f) { v.push($f); })*
            v
        }
    };
}

features!(
    "sse4.2", "popcnt", "avx", "avx2", "bmi2", "fma", "avx512f", "avx512bw", "avx512cd",
    "avx512dq", "avx512vl",
);

#[cfg(not(target_arch = "x86_64"))]
fn cpu_features() -> Vec<&'static str> {
    Vec::new()
}

/// The highest x86-64 microarchitecture level whose features (of those reported) all
/// appear in `have`.
pub fn level(have: &[&str]) -> &'static str {
    let all = |need: &[&str]| need.iter().all(|f| have.contains(f));
    if !cfg!(target_arch = "x86_64") {
        "not x86-64"
    } else if all(&[
        "avx2", "fma", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl",
    ]) {
        "x86-64-v4"
    } else if all(&["sse4.2", "popcnt", "avx", "avx2", "bmi2", "fma"]) {
        "x86-64-v3"
    } else if all(&["sse4.2", "popcnt"]) {
        "x86-64-v2"
    } else {
        "x86-64"
    }
}

/// The `model name` of the first processor in /proc/cpuinfo's text.
pub fn cpu_model_of(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim() == "model name")
        .map(|(_, v)| v.trim().to_string())
}

/// This machine and this binary.
pub fn this() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| cpu_model_of(&t))
        .unwrap_or_else(|| "unknown".to_string());
    let built = built_features();
    let cpu = cpu_features();
    Machine {
        cpu_model,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        simd_built: level(&built),
        simd_built_features: built,
        simd_cpu: level(&cpu),
        simd_cpu_features: cpu,
    }
}

impl Machine {
    /// One line for a table's head.
    pub fn line(&self) -> String {
        format!(
            "CPU: {} ({} cores); binary built for {} ({}), CPU has {} ({})",
            self.cpu_model,
            self.cores,
            self.simd_built,
            self.simd_built_features.join(" "),
            self.simd_cpu,
            self.simd_cpu_features.join(" ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_name_is_read_from_cpuinfo() {
        let text = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\nflags\t: fpu\n\
                    processor\t: 1\nmodel name\t: AMD EPYC 7B13\n";
        assert_eq!(cpu_model_of(text).as_deref(), Some("AMD EPYC 7B13"));
        assert_eq!(cpu_model_of("processor : 0\n"), None);
    }

    #[test]
    fn levels_need_all_their_features() {
        let v3 = ["sse4.2", "popcnt", "avx", "avx2", "bmi2", "fma"];
        assert_eq!(level(&v3), "x86-64-v3");
        assert_eq!(level(&v3[..5]), "x86-64-v2");
        let mut v4 = v3.to_vec();
        v4.extend(["avx512f", "avx512bw", "avx512cd", "avx512dq"]);
        // AVX-512 without VL is not v4.
        assert_eq!(level(&v4), "x86-64-v3");
        v4.push("avx512vl");
        assert_eq!(level(&v4), "x86-64-v4");
        assert_eq!(level(&[]), "x86-64");
    }

    #[test]
    fn the_cpu_has_what_the_binary_was_built_for() {
        // The binary runs, so every feature it was compiled to use is there.
        let m = this();
        for f in &m.simd_built_features {
            assert!(m.simd_cpu_features.contains(f), "{f}: {m:?}");
        }
        assert!(m.line().contains(m.simd_built));
    }
}
