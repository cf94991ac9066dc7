//! JSON doubles parse exactly: the workspace enables serde_json's `float_roundtrip`, because
//! its default parser is not correctly rounded (about 1 in 6 doubles Python wrote, as the bag
//! tests read them back, came out an ulp off). Every shortest round-trip form (Rust's
//! `{:?}` and `{:e}`, Python's `repr`), the full decimal expansion and serde_json's own output
//! must give back the same bits, as a bare `f64` and inside a `Value`.

/// SplitMix64: a fixed seed, so a failure names the same doubles every run.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// How Python's `repr` writes `x` (shortest digits, exponent when < 1e-4 or >= 1e16, with a
/// sign and at least two exponent digits).
fn python_repr(x: f64) -> String {
    let e = format!("{x:e}");
    let (mantissa, exp) = e.split_once('e').unwrap();
    let exp: i32 = exp.parse().unwrap();
    if x != 0.0 && !(-4..16).contains(&exp) {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exp.abs())
    } else {
        let s = format!("{x}");
        if s.contains('.') {
            s
        } else {
            format!("{s}.0")
        }
    }
}

fn check(x: f64, text: &str) {
    let parsed: f64 = serde_json::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
    assert_eq!(
        parsed.to_bits(),
        x.to_bits(),
        "{text} parsed as {parsed:?}, not {x:?}"
    );
    let doc: serde_json::Value = serde_json::from_str(&format!("{{\"v\": [{text}]}}")).unwrap();
    let in_value = doc["v"][0].as_f64().unwrap();
    assert_eq!(
        in_value.to_bits(),
        x.to_bits(),
        "{text} in a Value: {in_value:?}"
    );
}

fn check_all_forms(x: f64) {
    check(x, &format!("{x:?}"));
    check(x, &format!("{x:e}"));
    check(x, &format!("{x}"));
    check(x, &python_repr(x));
    check(x, &serde_json::to_string(&x).unwrap());
}

#[test]
fn tricky_doubles_round_trip_exactly() {
    assert_eq!(python_repr(0.1 + 0.2), "0.30000000000000004");
    assert_eq!(python_repr(1e-5), "1e-05");
    assert_eq!(python_repr(1.5e300), "1.5e+300");
    check(0.1 + 0.2, "0.30000000000000004");
    check(f64::MIN_POSITIVE, "2.2250738585072014e-308");
    // The largest subnormal, the smallest one, and numbers famous for breaking parsers.
    check(
        f64::from_bits(0x000f_ffff_ffff_ffff),
        "2.225073858507201e-308",
    );
    check(f64::from_bits(1), "5e-324");
    check(f64::from_bits(1), "4.9406564584124654e-324");
    check(f64::MAX, "1.7976931348623157e+308");
    check(9_007_199_254_740_992.0, "9007199254740993");
    check(f64::from_bits(3), "1.5e-323");
    check(
        0.1,
        "0.1000000000000000055511151231257827021181583404541015625",
    );
    for x in [
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.1,
        1.0 / 3.0,
        std::f64::consts::PI,
        f64::EPSILON,
        f64::MAX,
        f64::MIN,
        f64::MIN_POSITIVE,
        123_456_789.125,
        1e23,
        8.41e21,
        5e-324,
    ] {
        check_all_forms(x);
    }
}

#[test]
fn seeded_random_doubles_round_trip_exactly() {
    let mut rng = SplitMix(0x05ee_d0ff_10a7);
    let mut n = 0;
    while n < 500 {
        let x = f64::from_bits(rng.next());
        if !x.is_finite() {
            continue;
        }
        check_all_forms(x);
        n += 1;
    }
    // Doubles of everyday size, where Python-written data lives.
    for _ in 0..500 {
        let unit = (rng.next() >> 11) as f64 / (1u64 << 53) as f64;
        let exp = (rng.next() % 40) as i32 - 20;
        check_all_forms((unit - 0.5) * 10f64.powi(exp));
    }
}
