//! `convoy supervise` on real hosts under faults: three network namespaces that reach each
//! other only through a fault-injecting relay of this test's own (delay, jitter, loss as
//! TCP suffers it: tests/common/relay.rs), each running the Supervisors of a group of rovers
//! against one `convoy sim` in the root namespace. One test drives a chain through 20 ms
//! +- 5 ms and 10 % loss on every link; another kills a namespace's processes mid-run and
//! brings it back.
//!
//! Needs root and `ip` (iproute2), as CI has; without them the tests fail saying so.
mod common;
#[path = "common/relay.rs"]
mod relay;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::netns::{ip, require_root_and_ip};
use common::*;
use relay::{Faults, Relay};

/// Hosts that share no link: namespace `i` has a veth pair of its own into the root
/// namespace (`net.(4i+2)/30` inside, `net.(4i+1)` outside) and one route, to the
/// simulator's address `net.254` on a bridge with no ports (this kernel has no dummy links). Between two namespaces there is no route
/// (forwarding stays off): their traffic goes through the relays, or not at all, whatever
/// addresses Zenoh's gossip tells them of. All removed on drop, even after a panic.
struct Hosts {
    tag: String,
    net: String,
    namespaces: Vec<String>,
    children: Vec<Option<Child>>,
}

impl Hosts {
    fn new(tag: &str, net: &str, n: usize) -> Hosts {
        require_root_and_ip();
        let mut hosts = Hosts {
            tag: tag.to_string(),
            net: net.to_string(),
            namespaces: Vec::new(),
            children: Vec::new(),
        };
        let dummy = format!("cvd{tag}");
        ip(&["link", "add", &dummy, "type", "bridge"]);
        ip(&["addr", "add", &format!("{net}.254/32"), "dev", &dummy]);
        ip(&["link", "set", &dummy, "up"]);
        for i in 0..n {
            let ns = format!("cvf{tag}-{i}");
            ip(&["netns", "add", &ns]);
            hosts.namespaces.push(ns.clone());
            let (outer, inner) = (format!("cvf{tag}o{i}"), format!("cvf{tag}i{i}"));
            ip(&[
                "link", "add", &outer, "type", "veth", "peer", "name", &inner,
            ]);
            ip(&["link", "set", &inner, "netns", &ns]);
            ip(&[
                "addr",
                "add",
                &format!("{}/30", hosts.outside(i)),
                "dev",
                &outer,
            ]);
            ip(&["link", "set", &outer, "up"]);
            ip(&[
                "-n",
                &ns,
                "addr",
                "add",
                &format!("{}/30", hosts.inside(i)),
                "dev",
                &inner,
            ]);
            ip(&["-n", &ns, "link", "set", &inner, "up"]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
            let sim = format!("{net}.254/32");
            ip(&["-n", &ns, "route", "add", &sim, "via", &hosts.outside(i)]);
        }
        hosts
    }

    /// Host `i`'s own address.
    fn inside(&self, i: usize) -> String {
        format!("{}.{}", self.net, 4 * i + 2)
    }

    /// The root namespace's end of host `i`'s link: where its relays listen.
    fn outside(&self, i: usize) -> String {
        format!("{}.{}", self.net, 4 * i + 1)
    }

    /// `convoy ARGS` inside namespace `i`, stdout and stderr to `dir/<name>.out|err`.
    fn spawn_in(&mut self, i: usize, dir: &Path, name: &str, args: &[String]) -> usize {
        let child = Command::new("ip")
            .args([
                "netns",
                "exec",
                &self.namespaces[i],
                env!("CARGO_BIN_EXE_convoy"),
            ])
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(std::fs::File::create(dir.join(format!("{name}.out"))).unwrap())
            .stderr(std::fs::File::create(dir.join(format!("{name}.err"))).unwrap())
            .spawn()
            .unwrap();
        self.children.push(Some(child));
        self.children.len() - 1
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for c in self.children.iter_mut().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in &self.namespaces {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
        let _ = Command::new("ip")
            .args(["link", "del", &format!("cvd{}", self.tag)])
            .status();
    }
}

/// `convoy sim` with info-level JSON logs (its contacts and command timeouts) to `log`.
fn start_sim(config: &Path, log: &Path) -> SimProcess {
    use std::io::{BufRead, BufReader};
    let mut child = convoy()
        .env("RUST_LOG", "info")
        .arg("sim")
        .arg(config)
        .arg("--log-json")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut addrs = std::collections::BTreeMap::new();
    while addrs.len() < FOLLOWERS + 1 {
        let Some(Ok(line)) = lines.next() else { break };
        if let ["listening", name, addr] = line.split_whitespace().collect::<Vec<_>>()[..] {
            addrs.insert(name.to_string(), addr.to_string());
        }
    }
    assert_eq!(
        addrs.len(),
        FOLLOWERS + 1,
        "the simulator did not listen: {addrs:?}"
    );
    SimProcess { child, addrs }
}

const FOLLOWERS: usize = 4;
/// Host 0: the Leader and Rover; host 1: Follower2 and Follower3; host 2: Follower4.
const GROUPS: [&[&str]; 3] = [
    &["Leader", "Rover"],
    &["Follower2", "Follower3"],
    &["Follower4"],
];
const ZENOH_PORT: u16 = 7447;

/// One test at a time: three hosts of Zenoh and convoy threads, a simulator and the relays
/// already fill two cores, and the figures are about the network, not about starved CPUs
/// (three at once: pose latency p99 0.8 s, and every target missed).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Puts this test's thread, and so the relays' threads, the simulator and the hosts it
/// starts from now on (they inherit it), ahead of other work on the machine (nice -10; the
/// test is root). The figures are about the network: on 2 cores that compilers beside it
/// kept at a load of 14-16, a host's process went 400-600 ms without a tick now and then,
/// and its follower stopped or its law misjudged its speed across the gap, whatever the
/// network did. The convoy's own CPU use still counts: a host that starves itself fails.
fn ahead_of_other_work() {
    // SAFETY: setpriority(2) on the calling thread (who = 0); it touches no memory.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, -10) };
    assert_eq!(
        rc,
        0,
        "setpriority(-10): {} (the test runs as root)",
        std::io::Error::last_os_error()
    );
}

/// One run's hosts, relays and simulator.
struct Setup {
    hosts: Hosts,
    dir: tempfile::TempDir,
    relays: Vec<Relay>,
    _sim: SimProcess,
    time_scale: f64,
    /// Last: released once the hosts, relays and simulator above are gone.
    _turn: std::sync::MutexGuard<'static, ()>,
}

/// A failed run keeps its directory (records, summaries, the simulator's log, each host's
/// stdout and stderr) and says where: a flake is then read from its own records, not
/// guessed at from a rerun that passes. `CONVOY_FAULTS_KEEP=1` keeps every run's.
impl Drop for Setup {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("CONVOY_FAULTS_KEEP").is_some() {
            self.dir.disable_cleanup(true);
            eprintln!("records of this run kept in {}", self.dir.path().display());
        }
    }
}

impl Setup {
    /// Every ordered pair of hosts (i, j) gets a relay on i's outside address to j's Zenoh
    /// listener, and host i connects to j only through it.
    fn new(tag: &str, faults: Faults, time_scale: f64, seconds: f64) -> Setup {
        let turn = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
        ahead_of_other_work();
        // A subnet of this test's own (tests of one binary run at once).
        let net = format!("10.214.{}", tag.parse::<u32>().unwrap_or(0) % 250 + 1);
        let hosts = Hosts::new(tag, &net, GROUPS.len());
        let dir = tempfile::tempdir().unwrap();
        let mut relays = Vec::new();
        for i in 0..GROUPS.len() {
            for j in (0..GROUPS.len()).filter(|&j| j != i) {
                let listen: SocketAddr = format!("{}:{}", hosts.outside(i), 7500 + j)
                    .parse()
                    .unwrap();
                let upstream: SocketAddr =
                    format!("{}:{ZENOH_PORT}", hosts.inside(j)).parse().unwrap();
                relays.push(Relay::start(listen, upstream, faults, (10 * i + j) as u64));
            }
        }
        let sim_cfg = write(
            dir.path(),
            "sim.toml",
            &config(&net, time_scale, seconds, ""),
        );
        let sim = start_sim(&sim_cfg, &dir.path().join("sim.log"));
        Setup {
            _turn: turn,
            hosts,
            dir,
            relays,
            _sim: sim,
            time_scale,
        }
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Host `i`'s config: `[zenoh]` listening on its own address, connecting to the others
    /// through its relays; `extra` more `[zenoh]` keys.
    fn host_config(&self, i: usize, seconds: f64, extra: &str) -> PathBuf {
        let h = &self.hosts;
        let connect: Vec<String> = (0..GROUPS.len())
            .filter(|&j| j != i)
            .map(|j| format!("\"tcp/{}:{}\"", h.outside(i), 7500 + j))
            .collect();
        let zenoh = format!(
            "[zenoh]\nconvoy = \"f{}\"\nlisten = [\"tcp/{}:{ZENOH_PORT}\"]\nconnect = [{}]\n{extra}",
            h.tag,
            h.inside(i),
            connect.join(", ")
        );
        let text = config(&h.net, self.time_scale, seconds, &zenoh);
        write(self.path(), &format!("host{i}.toml"), &text)
    }

    /// `convoy supervise` of host `i`'s group, records in `dir/<name>`.
    fn supervise(&mut self, i: usize, name: &str, seconds: f64, extra: &str) -> usize {
        let cfg = self.host_config(i, seconds, extra);
        let mut args = vec!["supervise".to_string(), cfg.display().to_string()];
        args.extend(["--out".into(), self.path().join(name).display().to_string()]);
        args.push("--rover".into());
        args.extend(GROUPS[i].iter().map(|s| s.to_string()));
        let dir = self.path().to_path_buf();
        self.hosts.spawn_in(i, &dir, name, &args)
    }

    /// Waits for child `k` (of `name`) to exit 0.
    fn finished(&mut self, k: usize, name: &str, within: Duration) -> String {
        let mut child = self.hosts.children[k].take().unwrap();
        let status = wait_exit(&mut child, within);
        let err =
            std::fs::read_to_string(self.path().join(format!("{name}.err"))).unwrap_or_default();
        assert!(status.success(), "{name} exited {status:?}:\n{err}");
        std::fs::read_to_string(self.path().join(format!("{name}.out"))).unwrap()
    }
}

fn config(net: &str, time_scale: f64, seconds: f64, zenoh: &str) -> String {
    format!(
        "[simulator]\nmode = \"external\"\nhost = \"{net}.254\"\nbase_port = 43000\ntime_scale = {time_scale}\ncommand_timeout_ms = 1000\n[run]\nseed = 5\nduration_s = {seconds}\n{zenoh}{}",
        chain_rovers(FOLLOWERS, None)
    )
}

/// Per follower of a summary.csv: (name, in band %, too close %, closest distance).
fn summary(out: &Path) -> Vec<(String, f64, f64, f64)> {
    let (h, rows) = read_csv(&out.join("summary.csv"));
    rows.iter()
        .map(|r| {
            let num = |c: &str| r[col(&h, c)].parse::<f64>().unwrap();
            (
                r[col(&h, "rover")].clone(),
                num("in_band_pct"),
                num("too_close_pct"),
                num("min_distance"),
            )
        })
        .collect()
}

/// The `future` count of a supervise's `poses refused: ...` line.
fn refused_as_future(stdout: &str) -> u64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("poses refused:"))
        .unwrap_or_else(|| panic!("no `poses refused` line in:\n{stdout}"));
    line.split([',', '('])
        .find_map(|part| part.trim().strip_prefix("future ")?.parse().ok())
        .unwrap_or_else(|| panic!("no future count in {line:?}"))
}

/// Per follower of a summary.csv: (name, watchdog stops, stale ticks).
fn watchdog_figures(out: &Path) -> Vec<(String, u64, u64)> {
    let (h, rows) = read_csv(&out.join("summary.csv"));
    rows.iter()
        .map(|r| {
            let num = |c: &str| r[col(&h, c)].parse::<u64>().unwrap();
            (
                r[col(&h, "rover")].clone(),
                num("watchdog_stops"),
                num("stale_ticks"),
            )
        })
        .collect()
}

/// `schedule started at unix N ns` of a supervise's stdout.
fn started_unix_ns(stdout: &str) -> u64 {
    stdout
        .lines()
        .find_map(|l| {
            l.strip_prefix("schedule started at unix ")?
                .strip_suffix(" ns")?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no start line in:\n{stdout}"))
}

fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// A follower's record rows: (time_s, watchdog cause, distance, leader).
fn rows(out: &Path, rover: &str) -> Vec<(f64, String, f64, String)> {
    let (h, rows) = read_csv(&out.join("records").join(format!("{rover}.csv")));
    rows.iter()
        .map(|r| {
            (
                r[col(&h, "time")].parse().unwrap(),
                r[col(&h, "watchdog")].clone(),
                r[col(&h, "distance")].parse().unwrap_or(f64::NAN),
                r[col(&h, "leader")].clone(),
            )
        })
        .collect()
}

/// The simulator's JSON log lines whose message contains `what`.
fn sim_events(log: &str, what: &str) -> Vec<serde_json::Value> {
    log.lines()
        .filter(|l| l.contains(what))
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The faults: 20 ms +- 5 ms on every link, and 10 % of chunks lost, each then
/// held for Linux's least retransmission timeout (200 ms), as TCP would deliver it.
const LOSSY: Faults = Faults {
    delay: Duration::from_millis(20),
    jitter: Duration::from_millis(5),
    loss: 0.10,
    rto: Duration::from_millis(200),
};

/// What the faults do, as the records show: a held chunk holds everything behind it on its
/// link, so a pose is now and then 220-235 ms in flight, and at the tick two periods on the
/// freshest pose may be 305-335 ms old, past the 300 ms watchdog: a one-tick stop (1-3 per
/// follower in a quiet 20 s run, 7-20 with the machine loaded), which the band leaves out
/// and which costs it nothing. What made this test flaky was a first pose held so, taken
/// by the clock measure for a sender 220 ms behind: every on-time pose after it was then
/// refused as from the future, for up to 2 s, and the follower stopped and fell out of its
/// band (Follower2 83 % in band, Follower3 too close). Hence the check that no host
/// refused a pose as from the future, beside the band.
#[test]
fn a_chain_through_delay_and_loss_keeps_its_band() {
    const SECONDS: f64 = 20.0;
    const TIME_SCALE: f64 = 1.0;
    let tag = format!("{}", std::process::id() % 10_000);
    let mut s = Setup::new(&tag, LOSSY, TIME_SCALE, SECONDS);
    let names = ["host0", "host1", "host2"];
    let kids: Vec<usize> = (0..3)
        .map(|i| s.supervise(i, names[i], SECONDS, ""))
        .collect();
    let wall = Duration::from_secs_f64(SECONDS / TIME_SCALE + 20.0);
    let outs: Vec<String> = kids
        .iter()
        .zip(names)
        .map(|(&k, n)| s.finished(k, n, wall))
        .collect();

    let (chunks, held) = s.relays.iter().fold((0, 0), |(c, h), r| {
        let n = &r.counts;
        (
            c + n.chunks.load(std::sync::atomic::Ordering::Relaxed),
            h + n.held.load(std::sync::atomic::Ordering::Relaxed),
        )
    });
    eprintln!("relays: {chunks} chunks, {held} held for a retransmission");
    assert!(
        chunks > 1000 && held > chunks / 20,
        "the relays did not carry the run: {chunks} chunks, {held} held"
    );
    for (i, out) in outs.iter().enumerate() {
        for l in out
            .lines()
            .filter(|l| l.starts_with("pose latency") || l.starts_with("poses refused"))
        {
            eprintln!("host {i}: {l}");
        }
    }
    // The hosts share one clock: no flight is negative, so no pose is from the future. One
    // refused as such is the clock measure taking a late flight (a held segment) for the
    // sender's offset, which stopped a follower for seconds (netboard/offset.rs).
    for (i, out) in outs.iter().enumerate() {
        assert_eq!(
            refused_as_future(out),
            0,
            "host {i} refused poses as from the future, with one clock for all:\n{out}"
        );
    }
    for n in names {
        for (rover, stops, stale) in watchdog_figures(&s.path().join(n)) {
            eprintln!("{rover}: {stops} watchdog stops, {stale} stale ticks");
        }
    }
    let mut got = Vec::new();
    for n in names {
        got.extend(summary(&s.path().join(n)));
    }
    eprintln!("in band, too close, closest: {got:?}");
    assert_eq!(got.len(), FOLLOWERS, "{got:?}");
    for (name, in_band, too_close, closest) in &got {
        assert!(
            *in_band >= 98.0,
            "{name}: {in_band} % in band through the faults (target 98 %)"
        );
        assert!(
            *too_close == 0.0 && *closest > 12.0,
            "{name}: too close ({too_close} % of ticks, closest {closest})"
        );
    }
    let log = std::fs::read_to_string(s.path().join("sim.log")).unwrap();
    let contacts = sim_events(&log, "contact between rovers");
    assert!(contacts.is_empty(), "contacts: {contacts:?}");
}

/// What a host killed mid-run left in the records.
struct Killed {
    s: Setup,
    /// Follower4's rows; the kill and the restart on its records' clock, s.
    f4: Vec<(f64, String, f64, String)>,
    kill_s: f64,
    back_s: f64,
}

/// The chain of 4 over three hosts without faults; host 1 (Follower2, Follower3) SIGKILLed
/// at 5 s and started again 3 s later; `host2` more `[zenoh]` keys for Follower4's host.
fn kill_and_restart(tag: &str, host2: &str) -> Killed {
    const SECONDS: f64 = 16.0;
    const TIME_SCALE: f64 = 1.0;
    const KILL_AT: Duration = Duration::from_secs(5);
    const DOWN_FOR: Duration = Duration::from_secs(3);
    let none = Faults {
        delay: Duration::ZERO,
        jitter: Duration::ZERO,
        loss: 0.0,
        rto: Duration::ZERO,
    };
    let mut s = Setup::new(tag, none, TIME_SCALE, SECONDS);
    let k0 = s.supervise(0, "host0", SECONDS, "");
    let k1 = s.supervise(1, "host1", SECONDS, "");
    let k2 = s.supervise(2, "host2", SECONDS, host2);
    std::thread::sleep(KILL_AT);
    // `ip netns exec` execs the binary: this is convoy itself, killed without a word.
    s.hosts.children[k1].as_mut().unwrap().kill().unwrap();
    let killed_ns = unix_now_ns();
    let _ = s.hosts.children[k1].take().unwrap().wait();
    std::thread::sleep(DOWN_FOR);
    let back_ns = unix_now_ns();
    // It outlives the others by a little: its leaving would stop Follower4 again.
    let rest = SECONDS - (KILL_AT + DOWN_FOR).as_secs_f64() * TIME_SCALE + 1.0;
    let k1b = s.supervise(1, "host1b", rest, "");
    let wall = Duration::from_secs_f64(SECONDS / TIME_SCALE + 20.0);
    let out2 = s.finished(k2, "host2", wall);
    s.finished(k0, "host0", wall);
    s.finished(k1b, "host1b", wall);
    let start = started_unix_ns(&out2);
    let sim_s = |unix: u64| (unix.saturating_sub(start)) as f64 / 1e9 * TIME_SCALE;
    let f4 = rows(&s.path().join("host2"), "Follower4");
    let (kill_s, back_s) = (sim_s(killed_ns), sim_s(back_ns));
    let before: Vec<_> = f4.iter().filter(|r| r.0 < kill_s).collect();
    // (A busy 2-core machine makes a pose late now and then: one stopped tick is no stop.)
    assert!(
        before
            .iter()
            .rev()
            .take(10)
            .filter(|r| r.1.is_empty())
            .count()
            >= 8,
        "Follower4 was not driving before the kill: {:?}",
        &before[before.len().saturating_sub(10)..]
    );
    Killed {
        s,
        f4,
        kill_s,
        back_s,
    }
}

impl Killed {
    /// The restarted host's followers drove most of their ticks; the killed host's rovers
    /// were stopped by the simulator's command timeout; nobody touched.
    fn check_rejoin_timeout_and_contacts(&self) {
        let tail: Vec<_> = self.f4.iter().rev().take(10).collect();
        assert!(
            tail.iter()
                .filter(|r| r.1.is_empty() && r.3 == "Follower3")
                .count()
                >= 8,
            "Follower4 did not follow Follower3 at the end: {tail:?}"
        );
        let again = self
            .f4
            .iter()
            .find(|r| r.0 > self.back_s && r.1.is_empty() && r.3 == "Follower3")
            .unwrap_or_else(|| panic!("Follower4 never followed Follower3 again"));
        eprintln!(
            "Follower4 followed Follower3 again {:.3} s after host 1 was restarted",
            again.0 - self.back_s
        );
        let dir = self.s.path();
        let rejoined = summary(&dir.join("host1b"));
        eprintln!("host 1 after its restart (in band, too close, closest): {rejoined:?}");
        for (name, ..) in &rejoined {
            let r = rows(&dir.join("host1b"), name);
            let driven = r.iter().filter(|r| r.1.is_empty()).count();
            if let Some(first) = r.iter().find(|r| r.1.is_empty()) {
                eprintln!(
                    "{name} drove again at {:.2} s of its run, {:.2} from {}",
                    first.0, first.2, first.3
                );
            }
            assert!(
                driven * 2 > r.len(),
                "{name} after the restart: {driven} of {} ticks driven",
                r.len()
            );
        }
        let log = std::fs::read_to_string(dir.join("sim.log")).unwrap();
        let mut timed_out: Vec<String> = sim_events(&log, "command timeout")
            .iter()
            .map(|v| v["fields"]["rover"].as_str().unwrap_or("?").to_string())
            .collect();
        timed_out.sort();
        timed_out.dedup();
        assert!(
            timed_out.iter().any(|r| r == "Follower2")
                && timed_out.iter().any(|r| r == "Follower3"),
            "the killed host's rovers were not stopped by the command timeout: {timed_out:?}"
        );
        let contacts = sim_events(&log, "contact between rovers");
        assert!(contacts.is_empty(), "contacts: {contacts:?}");
    }
}

#[test]
fn a_killed_host_stops_the_rovers_behind_and_its_supervisors_rejoin() {
    let k = kill_and_restart(&format!("{}", std::process::id() % 10_000 + 1), "");
    let stop =
        k.f4.iter()
            .find(|r| r.0 >= k.kill_s && !r.1.is_empty())
            .unwrap_or_else(|| {
                panic!(
                    "Follower4 never stopped after the kill at {:.2} s",
                    k.kill_s
                )
            });
    let detected = stop.0 - k.kill_s;
    eprintln!(
        "Follower4 stopped {detected:.3} s after the kill ({})",
        stop.1
    );
    assert!(
        detected <= 1.0,
        "Follower4 stopped {detected:.3} s after its leader's host was killed"
    );
    let down: Vec<_> =
        k.f4.iter()
            .filter(|r| r.0 > stop.0 && r.0 < k.back_s)
            .collect();
    assert!(
        down.iter().all(|r| !r.1.is_empty()),
        "Follower4 drove while its leader's host was down"
    );
    k.check_rejoin_timeout_and_contacts();
}

#[test]
fn with_relink_the_rover_behind_a_killed_host_follows_the_next_live_one() {
    let k = kill_and_restart(
        &format!("{}", std::process::id() % 10_000 + 2),
        "relink = true\n",
    );
    let relinked =
        k.f4.iter()
            .find(|r| r.0 >= k.kill_s && r.3 == "Rover")
            .unwrap_or_else(|| {
                panic!(
                    "Follower4 never relinked after the kill at {:.2} s",
                    k.kill_s
                )
            });
    let took = relinked.0 - k.kill_s;
    eprintln!("Follower4 relinked to Rover {took:.3} s after the kill");
    assert!(took <= 1.0, "Follower4 relinked {took:.3} s after the kill");
    // Until the host is back it follows Rover (two gaps out; its safety filter keeps it
    // off the stopped rovers between), never the dead Follower3.
    let down: Vec<_> =
        k.f4.iter()
            .filter(|r| r.0 > relinked.0 && r.0 < k.back_s)
            .collect();
    assert!(
        down.iter().all(|r| r.3 == "Rover"),
        "Follower4 left Rover while host 1 was down: {:?}",
        down.iter().filter(|r| r.3 != "Rover").collect::<Vec<_>>()
    );
    let driven = down.iter().filter(|r| r.1.is_empty()).count();
    let closest = down
        .iter()
        .map(|r| r.2)
        .filter(|d| d.is_finite())
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "relinked: {driven} of {} ticks driven, closest to Rover {closest:.2}",
        down.len()
    );
    assert!(
        driven * 2 > down.len(),
        "Follower4 relinked but stopped: {driven} of {} ticks",
        down.len()
    );
    k.check_rejoin_timeout_and_contacts();
}
