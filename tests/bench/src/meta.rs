//! The run header of every suite's JSON document: the machine, the code, the date and the
//! command, gathered and written the same way by every suite.

use std::path::Path;
use std::process::Command;
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

/// Where, on what code, when and how a suite ran.
#[derive(Clone, Debug, Serialize)]
pub struct Meta {
    /// When the suite started: UTC, RFC 3339 (`2026-12-15T04:13:22Z`).
    pub date_utc: String,
    /// The exact command line, one element per argument.
    pub command: Vec<String>,
    /// The smaller sizes of `--quick`.
    pub quick: bool,
    /// A debug build, whose figures mean nothing.
    pub debug_build: bool,
    /// The code measured.
    pub git: Git,
    /// The machine it ran on.
    pub machine: Machine,
}

/// The checkout the binary was built from.
#[derive(Clone, Debug, Serialize)]
pub struct Git {
    /// `git rev-parse HEAD`; `unknown` outside a checkout.
    pub commit: String,
    /// Whether tracked files differ from that commit (`git status --untracked-files=no`);
    /// `None` outside a checkout.
    pub dirty: Option<bool>,
}

/// The machine.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// The host's name (`/proc/sys/kernel/hostname`).
    pub hostname: String,
    /// The CPU's model name in `/proc/cpuinfo`.
    pub cpu_model: String,
    /// Logical CPUs listed in `/proc/cpuinfo`.
    pub cpus: usize,
    /// Hardware threads this process may use (the suites' threads share them).
    pub available_parallelism: usize,
    /// Total memory (`MemTotal` of `/proc/meminfo`), GiB; NaN where it is not there.
    pub memory_gib: f64,
}

impl Meta {
    /// The header of a suite starting now.
    pub fn now(quick: bool) -> Meta {
        Meta {
            date_utc: rfc3339_utc(SystemTime::now()),
            command: std::env::args().collect(),
            quick,
            debug_build: cfg!(debug_assertions),
            git: Git::of(Path::new(env!("CARGO_MANIFEST_DIR"))),
            machine: Machine::this(),
        }
    }

    /// The command as a shell would take it back: arguments with spaces or quotes are quoted.
    pub fn command_line(&self) -> String {
        self.command
            .iter()
            .map(|argument| shell_quoted(argument))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

impl Git {
    fn of(checkout: &Path) -> Git {
        let git = |args: &[&str]| {
            Command::new("git")
                .arg("-C")
                .arg(checkout)
                .args(args)
                .output()
                .ok()
                .filter(|output| output.status.success())
                .map(|output| String::from_utf8_lossy(&output.stdout).trim().to_owned())
        };
        Git {
            commit: git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".to_owned()),
            dirty: git(&["status", "--porcelain", "--untracked-files=no"])
                .map(|changes| !changes.is_empty()),
        }
    }
}

impl Machine {
    fn this() -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find_map(|line| line.strip_prefix("model name"))
            .map(|rest| rest.trim_start_matches([' ', '\t', ':']).to_owned())
            .unwrap_or_else(|| "unknown".to_owned());
        let cpus = cpuinfo
            .lines()
            .filter(|line| {
                line.split(':')
                    .next()
                    .is_some_and(|key| key.trim() == "processor")
            })
            .count();
        let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
        let memory_gib =
            proc_kib(&meminfo, "MemTotal:").map_or(f64::NAN, |kib| kib / 1024.0 / 1024.0);
        let hostname = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|name| name.trim().to_owned())
            .unwrap_or_else(|_| "unknown".to_owned());
        Machine {
            hostname,
            cpu_model,
            cpus,
            available_parallelism: std::thread::available_parallelism().map_or(1, usize::from),
            memory_gib,
        }
    }
}

/// The value of the line `field` (`MemTotal:`, `VmRSS:`) of a `/proc` file's `text`, in the
/// kibibytes (`kB`) such files count in.
pub fn proc_kib(text: &str, field: &str) -> Option<f64> {
    text.lines()
        .find_map(|line| line.strip_prefix(field))
        .and_then(|rest| {
            rest.trim()
                .trim_end_matches("kB")
                .trim()
                .parse::<f64>()
                .ok()
        })
}

/// `time` as `YYYY-MM-DDTHH:MM:SSZ` (civil-from-days, Howard Hinnant's algorithm).
fn rfc3339_utc(time: SystemTime) -> String {
    let secs = time
        .duration_since(UNIX_EPOCH)
        .map_or(0, |elapsed| elapsed.as_secs());
    let days = i64::try_from(secs / 86_400).unwrap_or(0);
    let (hour, minute, second) = ((secs % 86_400) / 3_600, (secs % 3_600) / 60, secs % 60);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{hour:02}:{minute:02}:{second:02}Z")
}

fn shell_quoted(argument: &str) -> String {
    let plain = !argument.is_empty()
        && argument
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,@%+".contains(c));
    if plain {
        argument.to_owned()
    } else {
        format!("'{}'", argument.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn dates_are_rfc3339_utc() {
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        let leap_day = UNIX_EPOCH + Duration::from_secs(951_782_400 + 3_723);
        assert_eq!(rfc3339_utc(leap_day), "2000-02-29T01:02:03Z");
        let now = Meta::now(true).date_utc;
        assert_eq!(now.len(), "2026-12-15T04:13:22Z".len(), "{now}");
    }

    #[test]
    fn the_header_names_the_machine_and_the_code() {
        let meta = Meta::now(false);
        assert!(meta.machine.cpus >= 1, "{meta:?}");
        assert!(!meta.command.is_empty());
        let known = meta.git.commit != "unknown";
        assert!(!known || meta.git.commit.len() == 40, "{meta:?}");
        assert_eq!(meta.git.dirty.is_some(), known, "{meta:?}");
    }

    #[test]
    fn arguments_with_spaces_are_quoted() {
        assert_eq!(shell_quoted("--out"), "--out");
        assert_eq!(shell_quoted("a b"), "'a b'");
        assert_eq!(shell_quoted("it's"), r"'it'\''s'");
    }
}
