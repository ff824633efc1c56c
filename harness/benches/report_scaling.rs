//! Reports that scale: a lagged-plant circle at a 1 ms control period recorded for 60 s and
//! for 3600 s of simulated time (`harness run`, lockstep, in a child process), then reported
//! (`harness report`, in a child process of its own), each with its wall time and peak RSS
//! (the kernel's peak RSS of a process's children, `getrusage`), and the recording's bytes per simulated second. Run with
//! `cargo bench -p cmor-harness --bench report_scaling` (about 3 GB of disk in the temp dir,
//! deleted after; `CMOR_REPORT_SCALING_S=60` for the short run alone).

use std::process::Command;
use std::time::Instant;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

/// Wall time (s) and peak resident set (MiB) of `harness ARGS`, which must succeed: measured
/// by a fresh copy of this program (`measure ARGS`), whose only child it is, so that the
/// kernel's peak RSS of its children is this one's.
fn measured(args: &[&str]) -> (f64, f64) {
    let output = Command::new(std::env::current_exe().expect("the bench's own path"))
        .arg("measure")
        .args(args)
        .output()
        .expect("the bench runs");
    assert!(output.status.success(), "harness {args:?}: {}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8_lossy(&output.stdout);
    let mut figures = text.split_whitespace().map(|f| f.parse::<f64>().expect("two figures"));
    (figures.next().expect("wall"), figures.next().expect("rss"))
}

/// `measure ARGS`: run `harness ARGS`, print its wall time (s) and peak RSS (MiB).
fn measure(args: &[String]) {
    use nix::sys::resource::{UsageWho, getrusage};
    let started = Instant::now();
    let status = Command::new(HARNESS).args(args).stdout(std::process::Stdio::null()).status().expect("harness runs");
    assert!(status.success(), "harness {args:?}: {status}");
    let usage = getrusage(UsageWho::RUSAGE_CHILDREN).expect("getrusage");
    // ru_maxrss is in KiB on Linux.
    println!("{} {}", started.elapsed().as_secs_f64(), usage.max_rss() as f64 / 1024.0);
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().is_some_and(|a| a == "measure") {
        return measure(&args[1..]);
    }
    let durations: Vec<f64> = match std::env::var("CMOR_REPORT_SCALING_S") {
        Ok(text) => text.split(',').map(|s| s.trim().parse().expect("seconds")).collect(),
        Err(_) => vec![60.0, 3600.0],
    };
    let dir = std::env::temp_dir().join("cmor-bench-report-scaling");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    println!("report scaling: lagged plant, R = 1.5 m circle at 1 m/s, 1 ms control period, lockstep");
    println!("| simulated | run wall | run peak RSS | MCAP | per simulated s | report wall | report peak RSS |");
    println!("|---|---|---|---|---|---|---|");
    for duration_s in durations {
        let file = dir.join(format!("soak-{duration_s}.toml"));
        std::fs::write(
            &file,
            format!(
                "name = \"soak-{duration_s}\"\nduration_s = {duration_s}\ncontrol_period_s = 0.001\nseed = 1\n\
                 [plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n\
                 [slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n\
                 # 1 ms does not fit a CAN bus: the instant medium, as in lockstep_speed.\n\
                 [bus]\nbitrate_bps = 1000000\nmodel = \"instant\"\n\
                 [trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n"
            ),
        )
        .unwrap();
        let out = dir.join("runs");
        let (run_s, run_mib) = measured(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        let run_dir = out.join(format!("soak-{duration_s}.compensated"));
        let mcap = std::fs::metadata(run_dir.join("recording.mcap")).map_or(0, |m| m.len());
        // `harness run` wrote a report already; this is the report alone, in a fresh process.
        let (report_s, report_mib) = measured(&["report", run_dir.to_str().unwrap()]);
        println!(
            "| {duration_s:.0} s | {run_s:.1} s | {run_mib:.0} MiB | {:.1} MB | {:.0} kB | {report_s:.1} s | {report_mib:.0} MiB |",
            mcap as f64 / 1e6,
            mcap as f64 / duration_s / 1e3,
        );
        let _ = std::fs::remove_dir_all(&run_dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
