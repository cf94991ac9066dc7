fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(2);
    let t: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2);
    let r = egtqc_core::bench::bench_update(n, t, 300, 30);
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
