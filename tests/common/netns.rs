//! Hosts of the tests' own: network namespaces on veth pairs into one bridge in the root
//! namespace (where the simulator runs), `convoy` processes inside them, and a thread of
//! the test moved into one. Everything is removed on drop, even after a panic.
use std::path::Path;
use std::process::{Child, Command};

/// Fails (never skips) when this test cannot make namespaces.
pub fn require_root_and_ip() {
    // SAFETY: geteuid has no preconditions and touches no memory.
    let euid = unsafe { libc::geteuid() };
    assert_eq!(
        euid, 0,
        "this test makes network namespaces (ip netns) and needs root; run it as root (CI does)"
    );
    let found = Command::new("ip").arg("-V").output();
    assert!(
        found.is_ok_and(|o| o.status.success()),
        "this test needs `ip` (iproute2) to make network namespaces; install it (CI has it)"
    );
}

/// Moves the calling thread into the namespace `name`: its sockets, and those of the
/// threads it spawns from now on, are that host's. Call it on a thread of its own.
pub fn enter(name: &str) {
    use std::os::fd::AsRawFd;
    let path = format!("/var/run/netns/{name}");
    let f = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    // SAFETY: setns(2) on an open namespace file; it changes only this thread's network
    // namespace and touches no memory of ours.
    let rc = unsafe { libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) };
    assert_eq!(rc, 0, "setns {path}: {}", std::io::Error::last_os_error());
}

/// Runs `ip ARGS`, panicking with its stderr on failure.
pub fn ip(args: &[&str]) {
    let o = Command::new("ip")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run `ip` (iproute2 is needed to make hosts): {e}"));
    assert!(
        o.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The namespaces, bridge and processes of one test.
pub struct Hosts {
    pub tag: String,
    pub namespaces: Vec<String>,
    pub children: Vec<Child>,
}

impl Hosts {
    /// A bridge `cvb<tag>` at `net.1/24` in the root namespace and `n` namespaces
    /// `cv<tag>-<i>` at `net.<i+2>` on veth pairs into it.
    pub fn new(tag: &str, net: &str, n: usize) -> Hosts {
        require_root_and_ip();
        let mut hosts = Hosts {
            tag: tag.to_string(),
            namespaces: Vec::new(),
            children: Vec::new(),
        };
        let bridge = format!("cvb{tag}");
        ip(&["link", "add", &bridge, "type", "bridge"]);
        ip(&["addr", "add", &format!("{net}.1/24"), "dev", &bridge]);
        ip(&["link", "set", &bridge, "up"]);
        for i in 0..n {
            let ns = format!("cv{tag}-{i}");
            ip(&["netns", "add", &ns]);
            hosts.namespaces.push(ns.clone());
            let (outer, inner) = (format!("cv{tag}o{i}"), format!("cv{tag}i{i}"));
            ip(&[
                "link", "add", &outer, "type", "veth", "peer", "name", &inner,
            ]);
            ip(&["link", "set", &inner, "netns", &ns]);
            ip(&["link", "set", &outer, "master", &bridge]);
            ip(&["link", "set", &outer, "up"]);
            let addr = format!("{net}.{}/24", i + 2);
            ip(&["-n", &ns, "addr", "add", &addr, "dev", &inner]);
            ip(&["-n", &ns, "link", "set", &inner, "up"]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// `convoy ARGS` inside namespace `i` with `RUST_LOG=log`, stdout and stderr to
    /// `dir/host<i>.out` and `.err`; returns its index in `children`.
    pub fn spawn_in(&mut self, i: usize, dir: &Path, log: &str, args: &[&str]) -> usize {
        let ns = &self.namespaces[i];
        let child = Command::new("ip")
            .args(["netns", "exec", ns, env!("CARGO_BIN_EXE_convoy")])
            .args(args)
            .env("RUST_LOG", log)
            .stdout(std::fs::File::create(dir.join(format!("host{i}.out"))).unwrap())
            .stderr(std::fs::File::create(dir.join(format!("host{i}.err"))).unwrap())
            .spawn()
            .unwrap();
        self.children.push(child);
        self.children.len() - 1
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in &self.namespaces {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
        // Deleting a namespace deletes its veth ends, and with them their peers.
        let _ = Command::new("ip")
            .args(["link", "del", &format!("cvb{}", self.tag)])
            .status();
    }
}
