//! The fuzzers' mutator (`tests/it/fuzz.rs`, `tests/it/bigbird.rs`): one seeded
//! mutation of a valid file's bytes.

use rand::rngs::StdRng;
use rand::RngExt;

/// Number tokens that break readers: huge, negative, non-integer, not finite.
const NUMBERS: [&str; 12] = [
    "1e308",
    "-1e308",
    "1e999",
    "NaN",
    "inf",
    "-1",
    "0",
    "3.7",
    "18446744073709551616",
    "4294967296",
    "1e-320",
    "-0",
];

/// One mutation of `bytes`, and what it was.
pub fn mutate(bytes: &[u8], rng: &mut StdRng) -> (Vec<u8>, String) {
    let mut out = bytes.to_vec();
    let n = out.len().max(1);
    let at = rng.random_range(0..n);
    let lines: Vec<&[u8]> = bytes.split_inclusive(|b| *b == b'\n').collect();
    let what = match rng.random_range(0..10) {
        0 => {
            let bit = rng.random_range(0..8);
            if let Some(b) = out.get_mut(at) {
                *b ^= 1 << bit;
            }
            format!("flip bit {bit} of byte {at}")
        }
        1 => {
            out.truncate(at);
            format!("truncate at {at}")
        }
        2 => {
            const JUNK: &[u8] = b"{}[]\",:\n0123456789e.-+ \\x\xff";
            let junk: Vec<u8> = (0..rng.random_range(1..9))
                .map(|_| JUNK[rng.random_range(0..JUNK.len())])
                .collect();
            out.splice(at..at, junk.iter().copied());
            format!("insert {junk:?} at {at}")
        }
        3 => {
            let end = (at + rng.random_range(1..64)).min(out.len());
            out.drain(at.min(end)..end);
            format!("delete {at}..{end}")
        }
        4 if !lines.is_empty() => {
            let k = rng.random_range(0..lines.len());
            let mut v: Vec<&[u8]> = lines.clone();
            v.insert(k, lines[k]);
            out = v.concat();
            format!("duplicate line {}", k + 1)
        }
        5 if lines.len() > 1 => {
            let (a, b) = (
                rng.random_range(0..lines.len()),
                rng.random_range(0..lines.len()),
            );
            let mut v = lines.clone();
            v.swap(a, b);
            out = v.concat();
            format!("swap lines {} and {}", a + 1, b + 1)
        }
        6 | 7 => {
            // The k-th number token replaced.
            let text = String::from_utf8_lossy(bytes).into_owned();
            let spans = number_spans(&text);
            if spans.is_empty() {
                return (out, "no number to replace".into());
            }
            let (s, e) = spans[rng.random_range(0..spans.len())];
            let with = NUMBERS[rng.random_range(0..NUMBERS.len())];
            let replaced = format!("{}{with}{}", &text[..s], &text[e..]);
            let what = format!("number {:?} at {s} → {with}", &text[s..e]);
            return (replaced.into_bytes(), what);
        }
        8 => {
            let depth = rng.random_range(64..2048);
            let nest = "[".repeat(depth) + &"]".repeat(depth);
            out.splice(at..at, nest.bytes());
            format!("insert {depth}-deep nesting at {at}")
        }
        _ => {
            out.splice(0..0, [0xef, 0xbb, 0xbf]);
            "BOM".into()
        }
    };
    (out, what)
}

/// Byte spans of the number tokens of `text` (a digit run with sign, point, exponent).
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let inside_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !inside_word {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || b"+-.eE".contains(&b[i])) {
                i += 1;
            }
            spans.push((s, i));
        } else {
            i += 1;
        }
    }
    spans
}
