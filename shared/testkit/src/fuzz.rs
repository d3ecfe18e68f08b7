//! Property tests for text parsers (config sections, scenario files) without a fuzzing crate: a
//! fixed-seed SplitMix64 draws random bytes, byte-level mutations of a valid text, and
//! "valid-ish" TOML — the valid text's table with values replaced, nudged, removed or added —
//! and [`check_parser`] asserts what every parser of the stack must do with them: never panic,
//! refuse with a message that names the field (or the line of a syntax error), and accept only
//! what it reads back the same from its own rendering.

use std::fmt::Debug;
use std::panic::{catch_unwind, AssertUnwindSafe};

use rand_core::{Rng, SeedableRng};
use toml::{Table, Value};

/// SplitMix64 (`rand_xoshiro`'s): a small, seeded, deterministic generator.
pub use rand_xoshiro::SplitMix64;

/// The generator seeded with `seed` (its first state).
pub fn seeded(seed: u64) -> SplitMix64 {
    SplitMix64::seed_from_u64(seed)
}

/// The draws the property tests make.
pub trait Draw {
    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize;
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64;
    /// True with probability `p`.
    fn chance(&mut self, p: f64) -> bool;
    /// One of `items`.
    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T;
}

impl Draw for SplitMix64 {
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Numbers a parser must survive.
const NASTY_FLOATS: [f64; 14] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e-300,
    -1e-9,
    1e9,
    1e308,
    -1e308,
    f64::MAX,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NAN,
];
const NASTY_INTS: [i64; 9] = [0, 1, -1, 2, 7, 1000, -1000, i64::MAX, i64::MIN];
const WORDS: [&str; 10] = [
    "",
    "auto",
    "lockstep",
    "realtime",
    "closed",
    "open",
    "sim",
    "shaper",
    "ünïcödé ☃",
    "\u{0}\u{7f}",
];

/// A random TOML value of any type; tables and arrays nest up to `depth`.
pub fn random_value(rng: &mut SplitMix64, depth: u32) -> Value {
    match rng.below(if depth == 0 { 5 } else { 7 }) {
        0 => Value::Float(*rng.pick(&NASTY_FLOATS)),
        1 => Value::Float((rng.unit() - 0.5) * 10f64.powi(rng.below(8) as i32 - 3)),
        2 => Value::Integer(*rng.pick(&NASTY_INTS)),
        3 => Value::String(rng.pick(&WORDS).to_string()),
        4 => Value::Boolean(rng.chance(0.5)),
        5 => Value::Array(
            (0..rng.below(10))
                .map(|_| random_value(rng, depth - 1))
                .collect(),
        ),
        _ => {
            let mut t = Table::new();
            for _ in 0..rng.below(4) {
                t.insert(random_key(rng), random_value(rng, depth - 1));
            }
            Value::Table(t)
        }
    }
}

fn random_key(rng: &mut SplitMix64) -> String {
    let n = 1 + rng.below(8);
    (0..n)
        .map(|_| (b'a' + rng.below(26) as u8) as char)
        .collect()
}

/// `v` changed a little: a number scaled, negated, rounded or shifted; an array with an entry
/// changed, added or removed; a string or boolean replaced — often still in range.
fn nudge(rng: &mut SplitMix64, v: &Value) -> Value {
    match v {
        Value::Float(x) => Value::Float(match rng.below(6) {
            0 => -x,
            1 => x * rng.pick(&[0.0, 0.1, 0.5, 2.0, 10.0, 1e6]),
            2 => x + rng.pick(&[-1.0, -1e-3, 1e-3, 1.0]),
            3 => x.round(),
            4 => *rng.pick(&NASTY_FLOATS),
            _ => x * (0.9 + 0.2 * rng.unit()),
        }),
        Value::Integer(i) => match rng.below(4) {
            0 => Value::Integer(i.wrapping_neg()),
            1 => Value::Integer(i.saturating_mul(*rng.pick(&[0, 2, 10, 1000]))),
            2 => Value::Float(*i as f64 + 0.5),
            _ => Value::Integer(i.saturating_add(*rng.pick(&[-1, 1]))),
        },
        Value::Array(a) => {
            let mut a = a.clone();
            match rng.below(3) {
                0 if !a.is_empty() => {
                    let i = rng.below(a.len());
                    a[i] = nudge(rng, &a[i].clone());
                }
                1 if !a.is_empty() => {
                    a.remove(rng.below(a.len()));
                }
                _ => {
                    let extra = a.first().cloned().unwrap_or(Value::Float(0.0));
                    a.push(nudge(rng, &extra));
                }
            }
            Value::Array(a)
        }
        Value::Table(t) => Value::Table(mutate_table(rng, t)),
        _ => random_value(rng, 1),
    }
}

/// `base` with one to three random changes somewhere in it: a value nudged ([`nudge`]) or
/// replaced by a random one, a key removed, an unknown key added; nested tables are changed
/// the same way.
pub fn mutate_table(rng: &mut SplitMix64, base: &Table) -> Table {
    let mut t = base.clone();
    for _ in 0..1 + rng.below(3) {
        let keys: Vec<String> = t.keys().cloned().collect();
        if keys.is_empty() || rng.chance(0.08) {
            t.insert(random_key(rng), random_value(rng, 2));
            continue;
        }
        let k = rng.pick(&keys).clone();
        match rng.below(10) {
            0 => {
                t.remove(&k);
            }
            1 | 2 => {
                t.insert(k, random_value(rng, 2));
            }
            _ => {
                let v = nudge(rng, &t[&k]);
                t.insert(k, v);
            }
        }
    }
    t
}

/// `text` with byte-level damage: characters deleted, inserted or replaced, a line repeated,
/// the end cut off.
pub fn mutate_text(rng: &mut SplitMix64, text: &str) -> String {
    let mut b = text.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        let i = rng.below(b.len() + 1);
        match rng.below(5) {
            0 if i < b.len() => {
                b.remove(i);
            }
            1 => b.insert(i, *rng.pick(b"=[]{}\"',.#\n 0-9e")),
            2 if i < b.len() => b[i] = rng.next_u64() as u8,
            3 => {
                let line: Vec<u8> = b[i..]
                    .iter()
                    .take_while(|&&c| c != b'\n')
                    .copied()
                    .collect();
                b.splice(i..i, line.into_iter().chain([b'\n']));
            }
            _ => b.truncate(i),
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// Random bytes (lossy UTF-8), up to `max` of them.
pub fn random_text(rng: &mut SplitMix64, max: usize) -> String {
    let n = rng.below(max + 1);
    let b: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
    String::from_utf8_lossy(&b).into_owned()
}

/// Case `i` of a run on the valid text `base`: random bytes (1 in 8), damaged text (1 in 4),
/// or valid-ish TOML (the rest).
pub fn case(rng: &mut SplitMix64, base: &str, base_table: &Table) -> String {
    match rng.below(8) {
        0 => random_text(rng, 200),
        1 | 2 => mutate_text(rng, base),
        _ => toml::to_string(&mutate_table(rng, base_table))
            .unwrap_or_else(|e| panic!("a generated table renders: {e}")),
    }
}

/// Every key of `t`, nested ones included.
pub fn keys(t: &Table) -> Vec<String> {
    let mut out = Vec::new();
    for (k, v) in t {
        out.push(k.clone());
        if let Value::Table(inner) = v {
            out.extend(keys(inner));
        }
    }
    out
}

/// Whether `text` has `word` as a word of its own (not inside a longer name: `q` is not in
/// `quoted`).
pub fn names_word(text: &str, word: &str) -> bool {
    let part = |c: char| c.is_alphanumeric() || c == '_';
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + word.len()..].chars().next();
        !before.is_some_and(part) && !after.is_some_and(part)
    })
}

/// What a run saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Inputs accepted (and read back the same from their rendering).
    pub accepted: usize,
    /// Inputs refused with a message naming a field or a line.
    pub refused: usize,
}

/// Runs `parse` on `cases` inputs drawn from `base` (a valid text) with `seed`, and asserts for
/// every one: `parse` does not panic; a refusal names one of `base`'s keys (a section's name is
/// not enough), an unknown field or section, or the line of a TOML syntax error; an accepted value renders (`render`) to a text that parses
/// to the same value (or, for a NaN a parser leaves unchecked, to the same rendering). Returns how many were accepted and refused; the input of a failure is in
/// the panic message.
pub fn check_parser<T: PartialEq + Debug>(
    name: &str,
    base: &str,
    seed: u64,
    cases: usize,
    parse: impl Fn(&str) -> Result<T, String>,
    render: impl Fn(&T) -> String,
) -> Tally {
    let base_table: Table =
        toml::from_str(base).unwrap_or_else(|e| panic!("{name}: the base text: {e}"));
    // A section's name is no field's: `[shaper] invalid type` names none.
    let names: Vec<String> = keys(&base_table)
        .into_iter()
        .filter(|k| !base_table.get(k).is_some_and(Value::is_table))
        .collect();
    // `UNSTUCK_FUZZ_CASES=N`, `UNSTUCK_FUZZ_SEED=S`: a longer run, or another one, by hand.
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    let cases = env("UNSTUCK_FUZZ_CASES").map_or(cases, |n| n as usize);
    let seed = env("UNSTUCK_FUZZ_SEED").unwrap_or(seed);
    let mut rng = seeded(seed);
    let mut tally = Tally::default();
    // `UNSTUCK_FUZZ_SHOW=1`: print every refusal (what a user would read).
    let show = std::env::var_os("UNSTUCK_FUZZ_SHOW").is_some();
    for i in 0..cases {
        let text = case(&mut rng, base, &base_table);
        let what = || format!("{name}, case {i} of seed {seed}:\n---\n{text}\n---");
        let parsed = catch_unwind(AssertUnwindSafe(|| parse(&text)))
            .unwrap_or_else(|_| panic!("{} panicked", what()));
        match parsed {
            Err(e) => {
                let named = names.iter().any(|k| names_word(&e, k))
                    || e.contains("unknown field")
                    || e.contains("unknown section")
                    || e.contains("must be a [section]")
                    || e.contains("line ");
                assert!(named, "{}: the refusal names no field: {e}", what());
                if show {
                    eprintln!("{name} refused: {e}");
                }
                tally.refused += 1;
            }
            Ok(v) => {
                let again = render(&v);
                let back = parse(&again).unwrap_or_else(|e| {
                    panic!(
                        "{}: accepted, but its rendering is refused: {e}\n{again}",
                        what()
                    )
                });
                // The same value, or (a NaN in a section its parser leaves unchecked because
                // it is not used, e.g. another backend's) the same rendering.
                assert!(
                    back == v || render(&back) == again,
                    "{}: rendered as\n{again}\nread back as {back:?}\nnot {v:?}",
                    what()
                );
                tally.accepted += 1;
            }
        }
    }
    tally
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_deterministic_and_mixes_good_and_bad() {
        let base = "a = 1.0\nb = [1, 2, 3]\n[c]\nd = \"x\"\n";
        let table: Table = toml::from_str(base).expect("base");
        let run = |seed| {
            let mut rng = seeded(seed);
            (0..50)
                .map(|_| case(&mut rng, base, &table))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        let parse = |t: &str| -> Result<Table, String> {
            let t: Table = toml::from_str(t).map_err(|e| format!("line {e}"))?;
            if t.values().any(|v| v.as_float().is_some_and(f64::is_nan)) {
                return Err("b: a NaN (not equal to itself: it cannot read back the same)".into());
            }
            match t.get("a") {
                Some(Value::Float(x)) if x.is_finite() => Ok(t),
                _ => Err("a: not a finite number".into()),
            }
        };
        let render = |t: &Table| toml::to_string(t).expect("renders");
        let tally = check_parser("demo", base, 1, 500, parse, render);
        assert!(tally.accepted > 50 && tally.refused > 50, "{tally:?}");
    }
}
