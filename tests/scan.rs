//! `scan()` and intruders over TCP against `convoy sim`: the ring of ranges sees a rock
//! ahead and the rover beside it, and an intruder answers its GPS by name.
mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::time::Duration;

use common::{chain_rovers, write, SimProcess};
use convoy::wire::Reply;

fn ask(stream: &mut TcpStream, reader: &mut BufReader<TcpStream>, line: &str) -> Reply {
    stream.write_all(format!("{line}\n").as_bytes()).unwrap();
    let mut reply = String::new();
    reader.read_line(&mut reply).unwrap();
    Reply::parse(&reply).unwrap_or_else(|e| panic!("{line}: {reply:?}: {e}"))
}

#[test]
fn scan_and_intruder_gps_over_tcp() {
    let dir = tempfile::tempdir().unwrap();
    // Rover at (1, 0.93) heading +z: a rock whose edge is 4.07 ahead; the intruder stands
    // 3 units to its right (east), broadside, until t = 1000 s.
    let cfg = write(
        dir.path(),
        "scan.toml",
        &format!(
            "[simulator]\nbase_port = 0\nlockstep = true\n{}\
             [[obstacle]]\nx = 1\nz = 7\nradius = 2\n\
             [[intruder]]\nname = \"Crosser\"\nx = 4.8\nz = 0.93\nheading_deg = 0\nspeed = 2\nstart_s = 1000\n",
            chain_rovers(1, None)
        ),
    );
    let sim = SimProcess::start(&cfg, &[]);
    let mut stream = TcpStream::connect(&sim.addrs["Rover"]).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let r = ask(&mut stream, &mut reader, "Rover,scan()");
    assert_eq!(r.instance, "Rover");
    assert_eq!(r.values.len(), 8, "{:?}", r.values);
    assert!((r.values[0] - 4.07).abs() < 1e-6, "{:?}", r.values);
    // The intruder's box side is 3.8 - 0.8 = 3.0 to the right.
    assert!((r.values[2] - 3.0).abs() < 1e-6, "{:?}", r.values);
    assert_eq!(r.values[4], 10.0, "nothing behind: {:?}", r.values);
    assert_eq!(r.values[6], 10.0, "nothing to the left: {:?}", r.values);
    let g = ask(&mut stream, &mut reader, "Crosser,GPS()");
    assert_eq!(
        (g.instance.as_str(), g.values.clone()),
        ("Crosser", vec![4.8, 0.93])
    );
    // Nobody drives it: a command is refused (no reply), and a step later it stands there.
    stream.write_all(b"Crosser,setLRPower(100,100)\n").unwrap();
    let t = ask(&mut stream, &mut reader, "World,step(50)");
    assert!((t.values[0] - 1.0).abs() < 1e-9, "{:?}", t.values);
    let g = ask(&mut stream, &mut reader, "Crosser,GPS()");
    assert_eq!(g.values, vec![4.8, 0.93]);
}
