//! `--rrd`: a rollout recorded to a rerun file when the studio is built with the `rerun`
//! feature, and a clear refusal (with the way to get it) when it is not.

use std::process::Command;

#[test]
fn sim_records_a_rerun_file_or_says_how_to_get_the_feature() {
    let dir = std::env::temp_dir().join(format!("dexdiff-rrd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rrd = dir.join("basic.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_studio"))
        .args(["--headless", "sim", "--scenario", "basic", "--seed", "1", "--policy", "expert", "--rrd"])
        .arg(&rrd)
        .output()
        .unwrap();
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    if cfg!(feature = "rerun") {
        assert!(o.status.success(), "{err}");
        assert!(out.contains("recorded") && out.contains("success=true"), "{out}");
        let bytes = std::fs::read(&rrd).unwrap();
        assert_eq!(&bytes[..4], b"RRF2", "a rerun .rrd stream");
        // 70 steps × 8 entities at least, plus the header.
        assert!(bytes.len() > 20_000, "{} bytes", bytes.len());
    } else {
        assert_eq!(o.status.code(), Some(1));
        assert!(err.contains("--features rerun") && err.contains("basic.rrd"), "{err}");
        assert!(!rrd.exists(), "nothing half-written");
    }
}
