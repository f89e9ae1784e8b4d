//! A terminal for the tests of terminal programs: a tmux server of the test's own (its own
//! socket, killed when dropped) running one session, typed into with send-keys and read
//! with capture-pane.
use std::process::{Command, Output};
use std::time::{Duration, Instant};

pub struct Tmux {
    socket: String,
    session: &'static str,
}

impl Tmux {
    /// Starts `command` in a `cols` x `rows` session named `session`.
    pub fn start(session: &'static str, cols: u16, rows: u16, command: &str) -> Tmux {
        let probe = Command::new("tmux").arg("-V").output();
        assert!(
            probe.as_ref().is_ok_and(|o| o.status.success()),
            "this test needs tmux (tests/run.sh installs it: apt-get install tmux): {probe:?}"
        );
        let t = Tmux {
            socket: format!("convoy-{session}-{}", std::process::id()),
            session,
        };
        let (x, y) = (cols.to_string(), rows.to_string());
        let o = t.run(&[
            "new-session",
            "-d",
            "-s",
            session,
            "-x",
            &x,
            "-y",
            &y,
            command,
        ]);
        assert!(o.status.success(), "tmux new-session: {o:?}");
        t
    }

    pub fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .unwrap()
    }

    pub fn screen(&self) -> String {
        let o = self.run(&["capture-pane", "-p", "-t", self.session]);
        String::from_utf8_lossy(&o.stdout).to_string()
    }

    /// Waits until `ok` holds for the screen, at most `within`; panics with the screen.
    pub fn wait_for(&self, ok: impl Fn(&str) -> bool, what: &str, within: Duration) -> String {
        let start = Instant::now();
        loop {
            let s = self.screen();
            if ok(&s) {
                return s;
            }
            assert!(
                start.elapsed() < within,
                "waited {within:?} for {what}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until the screen shows `want`.
    pub fn wait_for_text(&self, want: &str, within: Duration) -> String {
        self.wait_for(|s| s.contains(want), &format!("{want:?}"), within)
    }

    /// Types keys (tmux names: `Up`, `Space`, `q`), one at a time as a person does.
    pub fn keys(&self, keys: &[&str]) {
        for k in keys {
            let o = self.run(&["send-keys", "-t", self.session, k]);
            assert!(o.status.success(), "send-keys {k}: {o:?}");
            std::thread::sleep(Duration::from_millis(30));
        }
    }

    pub fn alive(&self) -> bool {
        self.run(&["has-session", "-t", self.session])
            .status
            .success()
    }

    /// Waits until the program in the session has exited, at most `within`.
    pub fn wait_gone(&self, within: Duration) {
        let start = Instant::now();
        while self.alive() {
            assert!(
                start.elapsed() < within,
                "still running {within:?} later:\n{}",
                self.screen()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}
