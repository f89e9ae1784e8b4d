//! `convoy bench zenoh` as a real process: two hosts (namespaces as root, as CI runs it),
//! every ping answered on every path, poses delivered, and the bytes a pose takes on the wire.
mod common;

use common::*;

#[test]
fn bench_zenoh_answers_every_ping_and_counts_the_wire() {
    // Between two namespaces, as CI runs it (root, ip): the test fails without them rather
    // than check only the loopback fallback.
    common::netns::require_root_and_ip();
    let out = convoy()
        .args([
            "bench",
            "zenoh",
            "--pings",
            "50",
            "--seconds",
            "0.3",
            "--json",
        ])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let trips = v["round_trips"].as_array().unwrap();
    // The board, then the convoy's QoS and its three choices undone one at a time.
    assert_eq!(trips.len(), 5, "{v}");
    assert!(trips[0]["path"].as_str().unwrap().contains("board"), "{v}");
    for t in trips {
        assert_eq!(
            (t["pings"].as_u64(), t["lost"].as_u64()),
            (Some(50), Some(0)),
            "{t}"
        );
        let (p50, p99) = (t["p50_us"].as_f64().unwrap(), t["p99_us"].as_f64().unwrap());
        assert!(p50 > 0.0 && p50 <= p99, "{t}");
    }
    for t in v["throughput"].as_array().unwrap() {
        let (sent, got) = (
            t["sent"].as_u64().unwrap(),
            t["delivered"].as_u64().unwrap(),
        );
        assert!(got > 0 && got <= sent, "{t}");
    }
    let hosts = v["hosts"].as_str().unwrap();
    assert!(hosts.starts_with("two network namespaces"), "{hosts}");
    // A 57-byte record in one TCP segment: Ethernet 14 + IP 20 + TCP 32 + Zenoh's
    // framing + 57, and a share of ACK-only segments.
    let bytes = v["wire"]["bytes_per_pose"].as_f64().unwrap();
    assert!((123.0..400.0).contains(&bytes), "{v}");
    assert!(
        v["wire"]["idle_packets_per_s"].as_f64().unwrap() > 0.0,
        "{v}"
    );
}
