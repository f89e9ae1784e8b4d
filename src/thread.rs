//! Named threads with a small, explicit stack: every long-lived thread of the daemon, the
//! simulator and the metrics endpoint is started here.
use std::thread::JoinHandle;

/// Stack of every thread started here. A chain of 256 followers has over 500 daemon and
/// simulator threads: a tick or a request needs a few KiB, the default would reserve
/// 2 MiB each.
pub const STACK_BYTES: usize = 256 * 1024;

/// Starts `body` on a thread called `name` with a [`STACK_BYTES`] stack.
pub fn spawn_named<T: Send + 'static>(
    name: impl Into<String>,
    body: impl FnOnce() -> T + Send + 'static,
) -> std::io::Result<JoinHandle<T>> {
    std::thread::Builder::new()
        .name(name.into())
        .stack_size(STACK_BYTES)
        .spawn(body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_named_thread_carries_its_name_and_returns_its_value() {
        let h = spawn_named("convoy-test", || {
            std::thread::current().name().map(str::to_string)
        })
        .unwrap();
        assert_eq!(h.join().unwrap().as_deref(), Some("convoy-test"));
    }
}
