//! [`Campaign`]: runs a decoder on the seeds, then on mutated cases; checks each case for
//! panics and oversized allocations; minimises, saves and reports what failed.

use std::cell::{Cell, RefCell};
use std::fmt::Write as _;
use std::io::Write as _;
use std::panic::{self, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::Once;
use std::time::Instant;

use crate::alloc::{self, Armed, Usage};
use crate::minimize::minimize;
use crate::mutate::{Mode, Mutator};
use crate::rng::{fnv1a, Rng};

/// Cases per target when `EGTQC_FUZZ_CASES` is not set.
pub const DEFAULT_CASES: usize = 10_000;

/// Campaign seed when `EGTQC_FUZZ_SEED` is not set.
const DEFAULT_SEED: u64 = 0x5eed_f022_e67c;

/// Cases per target: `EGTQC_FUZZ_CASES`, else [`DEFAULT_CASES`].
pub fn cases() -> usize {
    env_number("EGTQC_FUZZ_CASES").map_or(DEFAULT_CASES, |n| n as usize)
}

/// The campaign seed: `EGTQC_FUZZ_SEED` (decimal or 0x-hex), else a fixed one.
pub fn seed() -> u64 {
    env_number("EGTQC_FUZZ_SEED").unwrap_or(DEFAULT_SEED)
}

fn env_number(name: &str) -> Option<u64> {
    let text = std::env::var(name).ok()?;
    let text = text.trim().replace('_', "");
    let parsed = match text.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => text.parse(),
    };
    match parsed {
        Ok(n) => Some(n),
        Err(_) => panic!("{name}={text} is not a number"),
    }
}

/// The allocation bound of a case: `max(floor, per_input_byte × input length)` bytes, for
/// the largest single allocation and for the peak of live bytes alike.
#[derive(Clone, Copy, Debug)]
pub struct Limit {
    /// Bytes allowed whatever the input's size.
    pub floor: usize,
    /// Bytes allowed per input byte.
    pub per_input_byte: usize,
}

impl Default for Limit {
    /// 16 MiB, or 64 bytes per input byte: a decoder may build a tree a few dozen times the
    /// size of its input, never one that a length field alone asks for.
    fn default() -> Self {
        Self {
            floor: 16 << 20,
            per_input_byte: 64,
        }
    }
}

impl Limit {
    fn bytes(&self, input_len: usize) -> usize {
        self.floor
            .max(self.per_input_byte.saturating_mul(input_len))
    }
}

/// What a campaign did.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The target's name.
    pub target: String,
    /// Cases run (seeds included).
    pub cases: usize,
    /// Cases the decoder accepted.
    pub ok: usize,
    /// Cases it rejected with an error.
    pub rejected: usize,
    /// Cases that panicked or allocated past the limit.
    pub failures: Vec<String>,
    /// The largest single allocation of any case, bytes.
    pub largest_alloc: usize,
    /// The largest live-bytes peak of any case, bytes.
    pub peak_alloc: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Makes a case from the seeds (a structure-aware mutation).
type Generate<'a> = Box<dyn FnMut(&mut Mutator, &[Vec<u8>]) -> Vec<u8> + 'a>;
/// Bytes a case declares it may allocate (see [`Campaign::limit_with`]).
type Declared<'a> = Box<dyn Fn(&[u8]) -> usize + 'a>;

/// One fuzz target: its seeds, how cases are made from them, the allocation limit.
pub struct Campaign<'a> {
    name: String,
    seeds: Vec<Vec<u8>>,
    mode: Mode,
    limit: Limit,
    cases: usize,
    generate: Option<Generate<'a>>,
    declared: Option<Declared<'a>>,
}

thread_local! {
    static IN_CASE: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Keeps the panics of fuzz cases off the terminal (they are reported with their input);
/// panics elsewhere reach the previous hook.
fn install_hook() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(Cell::get) {
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                let text = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                LAST_PANIC.with(|p| *p.borrow_mut() = format!("{text}{at}"));
            } else {
                previous(info);
            }
        }));
    });
}

/// How one case went.
enum Outcome {
    Ok,
    Rejected,
    Panic(String),
    TooMuch(Usage, usize),
}

impl Outcome {
    fn failed(&self) -> bool {
        matches!(self, Outcome::Panic(_) | Outcome::TooMuch(..))
    }
}

impl<'a> Campaign<'a> {
    /// A target named `name` (e.g. `cdr/Observation`) driven from `seeds`, real valid
    /// inputs; [`cases`] cases, binary mutations, the default [`Limit`].
    pub fn new(name: impl Into<String>, seeds: Vec<Vec<u8>>) -> Self {
        assert!(!seeds.is_empty(), "a campaign needs at least one seed");
        Self {
            name: name.into(),
            seeds,
            mode: Mode::Binary,
            limit: Limit::default(),
            cases: cases(),
            generate: None,
            declared: None,
        }
    }

    /// Text mutations (see [`Mode::Text`]).
    pub fn text(mut self) -> Self {
        self.mode = Mode::Text;
        self
    }

    /// Another allocation limit.
    pub fn limit(mut self, limit: Limit) -> Self {
        self.limit = limit;
        self
    }

    /// Widens each case's limit by `declared(input)` bytes: for formats where the input
    /// itself declares a size to allocate (a replay capacity in a checkpoint's configuration),
    /// which is by design and not driven by a length field.
    pub fn limit_with(mut self, declared: impl Fn(&[u8]) -> usize + 'a) -> Self {
        self.declared = Some(Box::new(declared));
        self
    }

    /// Another number of cases.
    pub fn cases(mut self, cases: usize) -> Self {
        self.cases = cases;
        self
    }

    /// Makes each case with `generate` (a structure-aware mutation that may call
    /// [`Mutator::mutate`]) instead of [`Mutator::case`].
    pub fn generate(
        mut self,
        generate: impl FnMut(&mut Mutator, &[Vec<u8>]) -> Vec<u8> + 'a,
    ) -> Self {
        self.generate = Some(Box::new(generate));
        self
    }

    /// Runs every seed (each must decode: `Ok`), then the mutated cases, through `decode`,
    /// which returns whether the decoder accepted the input (`Err` counts as a rejection, not
    /// a failure). Failing inputs are minimised and saved under `EGTQC_FUZZ_OUT` (default
    /// `$TMPDIR/egtqc-fuzz`); the report goes to stderr and, when `EGTQC_FUZZ_REPORT` names a
    /// file, is appended to it as a JSON line.
    ///
    /// # Panics
    /// When a seed is rejected, or any case panicked or allocated past the limit: the message
    /// lists each failure with its case and the saved input.
    pub fn run(mut self, mut decode: impl FnMut(&[u8]) -> bool) -> Report {
        install_hook();
        let counting = alloc::installed();
        let start = Instant::now();
        let mut report = Report {
            target: self.name.clone(),
            ..Report::default()
        };
        let base = seed() ^ fnv1a(self.name.as_bytes());
        let only = env_number("EGTQC_FUZZ_CASE").map(|c| c as usize);
        for (i, s) in self.seeds.iter().enumerate() {
            let (outcome, _) = self.check(&mut decode, s, counting);
            assert!(
                matches!(outcome, Outcome::Ok),
                "{}: seed {i} is not decoded as valid ({}) — the harness would only test \
                 rejections",
                self.name,
                describe(&outcome)
            );
        }
        for case in 0..self.cases {
            if only.is_some_and(|c| c != case) {
                continue;
            }
            let rng = Rng::new(base ^ (case as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
            let mut m = Mutator::new(rng, self.mode);
            let input = match &mut self.generate {
                Some(g) => g(&mut m, &self.seeds),
                None => m.case(&self.seeds),
            };
            if only.is_some() {
                eprintln!("{} case {case}: {}", self.name, hex(&input, usize::MAX));
            }
            alloc::set_context(&self.name, case);
            let (outcome, usage) = self.check(&mut decode, &input, counting);
            report.largest_alloc = report.largest_alloc.max(usage.largest);
            report.peak_alloc = report.peak_alloc.max(usage.peak);
            report.cases += 1;
            match &outcome {
                Outcome::Ok => report.ok += 1,
                Outcome::Rejected => report.rejected += 1,
                _ => {}
            }
            if outcome.failed() && report.failures.len() < 5 {
                let line = self.failure(&mut decode, case, &input, &outcome, counting);
                report.failures.push(line);
            } else if outcome.failed() {
                report
                    .failures
                    .push(format!("case {case}: {}", describe(&outcome)));
            }
        }
        report.cases += self.seeds.len();
        report.ok += self.seeds.len();
        report.seconds = start.elapsed().as_secs_f64();
        self.publish(&report, counting);
        assert!(
            report.failures.is_empty(),
            "{}: {} of {} cases failed:\n{}",
            self.name,
            report.failures.len(),
            report.cases,
            report.failures.join("\n")
        );
        report
    }

    fn check(
        &self,
        decode: &mut impl FnMut(&[u8]) -> bool,
        input: &[u8],
        counting: bool,
    ) -> (Outcome, Usage) {
        IN_CASE.with(|c| c.set(true));
        let armed = Armed::new();
        let result = panic::catch_unwind(AssertUnwindSafe(|| decode(input)));
        let usage = armed.finish();
        IN_CASE.with(|c| c.set(false));
        let declared = self.declared.as_ref().map_or(0, |d| d(input));
        let limit = self.limit.bytes(input.len()).saturating_add(declared);
        let outcome = match result {
            Err(_) => Outcome::Panic(LAST_PANIC.with(|p| p.borrow().clone())),
            Ok(_) if counting && (usage.largest > limit || usage.peak > limit) => {
                Outcome::TooMuch(usage, limit)
            }
            Ok(true) => Outcome::Ok,
            Ok(false) => Outcome::Rejected,
        };
        (outcome, usage)
    }

    /// Minimises a failing input, saves both versions and describes the failure.
    fn failure(
        &self,
        decode: &mut impl FnMut(&[u8]) -> bool,
        case: usize,
        input: &[u8],
        outcome: &Outcome,
        counting: bool,
    ) -> String {
        let panicked = matches!(outcome, Outcome::Panic(_));
        let small = minimize(input, 3000, |c| {
            let (o, _) = self.check(decode, c, counting);
            o.failed() && matches!(o, Outcome::Panic(_)) == panicked
        });
        let dir = std::env::var_os("EGTQC_FUZZ_OUT")
            .map(PathBuf::from)
            .unwrap_or_else(|| std::env::temp_dir().join("egtqc-fuzz"));
        let stem = self.name.replace(['/', ':', ' '], "_");
        let path = dir.join(format!("{stem}-case{case}.min.bin"));
        let saved = std::fs::create_dir_all(&dir)
            .and_then(|()| std::fs::write(dir.join(format!("{stem}-case{case}.bin")), input))
            .and_then(|()| std::fs::write(&path, &small));
        let place = match saved {
            Ok(()) => path.display().to_string(),
            Err(e) => format!("(not saved: {e})"),
        };
        format!(
            "case {case}: {}; minimal input ({} of {} bytes, {place}): {}",
            describe(outcome),
            small.len(),
            input.len(),
            hex(&small, 256)
        )
    }

    fn publish(&self, r: &Report, counting: bool) {
        let alloc = if counting {
            format!(
                "largest allocation {} B, peak {} B (limit {} B + {} B/input byte)",
                r.largest_alloc, r.peak_alloc, self.limit.floor, self.limit.per_input_byte
            )
        } else {
            "allocations not measured (no counting allocator)".to_string()
        };
        eprintln!(
            "egtqc-fuzz {}: {} cases in {:.2} s ({} ok, {} rejected, {} failed); {alloc}",
            r.target,
            r.cases,
            r.seconds,
            r.ok,
            r.rejected,
            r.failures.len()
        );
        if let Some(path) = std::env::var_os("EGTQC_FUZZ_REPORT") {
            let line = format!(
                "{{\"target\":\"{}\",\"cases\":{},\"ok\":{},\"rejected\":{},\"failures\":{},\
                 \"largest_alloc\":{},\"peak_alloc\":{},\"seconds\":{:.3},\"seed\":{}}}\n",
                r.target,
                r.cases,
                r.ok,
                r.rejected,
                r.failures.len(),
                r.largest_alloc,
                r.peak_alloc,
                r.seconds,
                seed()
            );
            let written = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .and_then(|mut f| f.write_all(line.as_bytes()));
            if let Err(e) = written {
                eprintln!(
                    "egtqc-fuzz: cannot append to {}: {e}",
                    PathBuf::from(path).display()
                );
            }
        }
    }
}

fn describe(o: &Outcome) -> String {
    match o {
        Outcome::Ok => "accepted".into(),
        Outcome::Rejected => "rejected".into(),
        Outcome::Panic(msg) => format!("panicked: {msg}"),
        Outcome::TooMuch(u, limit) => format!(
            "allocated too much: largest {} B, peak {} B, limit {limit} B",
            u.largest, u.peak
        ),
    }
}

fn hex(bytes: &[u8], max: usize) -> String {
    let mut s = String::new();
    for b in bytes.iter().take(max) {
        let _ = write!(s, "{b:02x}");
    }
    if bytes.len() > max {
        s.push('…');
    }
    s
}
