//! `cargo run --release -p safemerge-server --example bench_client -- HOST:PORT [N] [STEPS]`:
//! µs per step round trip of the Rust client against a running server (world of N envs).

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let addr = args.first().map_or("127.0.0.1:50051", String::as_str);
    let n = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let steps = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2000);
    match safemerge_server::bench::time_steps(addr, n, steps / 10 + 1, steps) {
        Ok(s) => println!(
            "N = {n}: {:.1} µs per step, {:.0} env-steps/s",
            s * 1e6,
            n as f64 / s
        ),
        Err(e) => {
            eprintln!("bench_client: {e}");
            std::process::exit(1);
        }
    }
}
