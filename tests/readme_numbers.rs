//! The README's measured numbers come from a committed run: every number it
//! quotes from the full demo carries the path of its source in
//! `docs/summary.json` (the demo's `summary.json`, committed), written right
//! after the number as an HTML comment, which Markdown does not show:
//!
//! ```text
//! marker-AE codes 0.962<!--s:nested[model=marker-ae].report.latent.mean-->
//! held out 3.21 mm<!--s:nested[model=marker-ae].report.held_out.rms_m-->
//! ```
//!
//! A path is `.`-separated keys; `[i]` indexes an array, `[key=value]` picks the
//! element of an array of objects (or of arrays, with a numeric key) whose
//! `key` is `value`. A unit after the number scales the JSON value: `mm`
//! (JSON metres) × 1000, `%` (JSON fraction) × 100. The number must equal the
//! JSON value rounded to the decimals shown. Inside the walk-through (between
//! the `numbers from docs/summary.json` markers) every decimal number must
//! carry a source.

use serde_json::Value;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const TAG: &str = "<!--s:";
const BEGIN: &str = "<!-- numbers from docs/summary.json: begin -->";
const END: &str = "<!-- numbers from docs/summary.json: end -->";

/// Splits a path into segments, keeping `[...]` (which may hold dots) whole.
fn segments(path: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth) = (Vec::new(), String::new(), 0);
    for c in path.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            '.' if depth == 0 => {
                out.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur);
    out
}

fn matches(v: &Value, want: &str) -> bool {
    match v {
        Value::String(s) => s == want,
        Value::Number(n) => n.to_string() == want,
        Value::Bool(b) => b.to_string() == want,
        _ => false,
    }
}

/// The value at `path` in `root`, or a message saying where the path broke.
fn lookup<'a>(root: &'a Value, path: &str) -> Result<&'a Value, String> {
    let mut v = root;
    for seg in segments(path) {
        let (key, rest) = seg.split_at(seg.find('[').unwrap_or(seg.len()));
        if !key.is_empty() {
            v = v
                .get(key)
                .ok_or_else(|| format!("{path}: no key {key:?}"))?;
        }
        for sel in rest.split('[').filter(|s| !s.is_empty()) {
            let sel = sel.trim_end_matches(']');
            let arr = v
                .as_array()
                .ok_or_else(|| format!("{path}: {sel} on a non-array"))?;
            v = match sel.split_once('=') {
                None => {
                    let i: usize = sel
                        .parse()
                        .map_err(|_| format!("{path}: bad index {sel}"))?;
                    arr.get(i)
                        .ok_or_else(|| format!("{path}: index {i} out of range"))?
                }
                Some((k, want)) => arr
                    .iter()
                    .find(|e| {
                        let f = match k.parse::<usize>() {
                            Ok(i) => e.get(i),
                            Err(_) => e.get(k),
                        };
                        f.is_some_and(|f| matches(f, want))
                    })
                    .ok_or_else(|| format!("{path}: no element with {k} = {want}"))?,
            };
        }
    }
    Ok(v)
}

/// One annotated number of the README.
#[derive(Debug)]
struct Quote {
    line: usize,
    text: String,
    decimals: usize,
    value: f64,
    scale: f64,
    path: String,
    /// Byte offsets of the number and of the end of its annotation.
    span: (usize, usize),
}

/// The number (and unit) that ends right before byte `at` of `s`.
fn number_before(s: &str, at: usize) -> Option<(usize, String, f64)> {
    let head = s[..at].trim_end();
    // a unit after the number: millimetres and percent scale, seconds and
    // metres do not
    let mut unit = (head, 1.0);
    for (u, scale) in [("mm", 1e3), ("%", 1e2), ("s", 1.0), ("m", 1.0)] {
        let h = head.strip_suffix(u).map(str::trim_end);
        if let Some(h) = h.filter(|h| h.ends_with(|c: char| c.is_ascii_digit())) {
            unit = (h, scale);
            break;
        }
    }
    let (head, scale) = unit;
    let start = head
        .char_indices()
        .rev()
        .take_while(|&(_, c)| c.is_ascii_digit() || c == '.' || c == ',' || c == '−' || c == '-')
        .last()
        .map(|(i, _)| i)?;
    let text = head[start..].trim_start_matches(',').to_string();
    (!text.is_empty()).then_some((start, text, scale))
}

fn quotes(readme: &str) -> Vec<Result<Quote, String>> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(i) = readme[from..].find(TAG) {
        let at = from + i;
        let line = readme[..at].lines().count();
        let Some(close) = readme[at..].find("-->") else {
            out.push(Err(format!("line {line}: unclosed {TAG}")));
            break;
        };
        let path = readme[at + TAG.len()..at + close].trim().to_string();
        from = at + close + 3;
        let Some((start, text, scale)) = number_before(readme, at) else {
            out.push(Err(format!("line {line}: no number before {TAG}{path}-->")));
            continue;
        };
        let clean = text.replace(',', "").replace('−', "-");
        let q = clean.parse::<f64>().map(|value| Quote {
            line,
            decimals: clean.split_once('.').map_or(0, |(_, d)| d.len()),
            text: text.clone(),
            value,
            scale,
            path,
            span: (start, from),
        });
        out.push(q.map_err(|e| format!("line {line}: {text:?} is not a number: {e}")));
    }
    out
}

fn check(q: &Quote, summary: &Value) -> Result<(), String> {
    let v = lookup(summary, &q.path)?
        .as_f64()
        .ok_or_else(|| format!("{}: not a number", q.path))?;
    let shown = v * q.scale;
    let tol = 0.5 * 10f64.powi(-(q.decimals as i32)) * (1.0 + 1e-9) + 1e-12;
    if (shown - q.value).abs() > tol {
        return Err(format!(
            "README line {}: {} but summary.json {} = {v} (shown as {shown:.*})",
            q.line, q.text, q.path, q.decimals
        ));
    }
    Ok(())
}

/// Decimal numbers in `s` outside the byte spans `covered`.
fn bare_decimals(s: &str, offset: usize, covered: &[(usize, usize)]) -> Vec<String> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    for i in 1..b.len().saturating_sub(1) {
        let is_decimal = b[i] == b'.' && b[i - 1].is_ascii_digit() && b[i + 1].is_ascii_digit();
        let pos = offset + i;
        if is_decimal && !covered.iter().any(|&(a, e)| pos >= a && pos < e) {
            let lo = s[..i]
                .rfind(|c: char| c.is_whitespace())
                .map_or(0, |j| j + 1);
            out.push(s[lo..(i + 8).min(s.len())].to_string());
        }
    }
    out
}

#[test]
fn readme_numbers_match_the_committed_summary() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let text = std::fs::read_to_string(repo().join("docs/summary.json")).unwrap();
    let summary: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        summary["quick"], false,
        "docs/summary.json must be a full demo run"
    );
    let qs: Vec<Quote> = quotes(&readme)
        .into_iter()
        .collect::<Result<_, _>>()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        qs.len() >= 30,
        "only {} annotated numbers in README.md",
        qs.len()
    );
    let errors: Vec<String> = qs.iter().filter_map(|q| check(q, &summary).err()).collect();
    assert!(
        errors.is_empty(),
        "README.md drifted from docs/summary.json:\n{}",
        errors.join("\n")
    );
    let (b, e) = (
        readme.find(BEGIN).expect("begin marker"),
        readme.find(END).expect("end marker"),
    );
    let covered: Vec<(usize, usize)> = qs.iter().map(|q| q.span).collect();
    let bare = bare_decimals(&readme[b..e], b, &covered);
    assert!(
        bare.is_empty(),
        "walk-through numbers without a source in summary.json: {bare:?}"
    );
}

#[test]
fn the_checker_catches_a_drifted_number() {
    let summary: Value = serde_json::from_str(
        r#"{"nested": [{"model": "pca", "rms_m": 0.00312, "acc": 0.9481}], "stages": [["data", 1.0], ["total", 415.4]]}"#,
    )
    .unwrap();
    let text = "PCA 3.12 mm<!--s:nested[model=pca].rms_m--> at 94.8 %<!--s:nested[0].acc--> in 415 s<!--s:stages[0=total][1]-->; wrong 0.949<!--s:nested[model=pca].acc-->";
    let qs: Vec<Quote> = quotes(text).into_iter().map(Result::unwrap).collect();
    assert_eq!(qs.len(), 4);
    for q in &qs[..3] {
        check(q, &summary).unwrap();
    }
    let e = check(&qs[3], &summary).unwrap_err();
    assert!(e.contains("0.949") && e.contains("0.9481"), "{e}");
    assert!(lookup(&summary, "nested[model=sheet].acc").is_err());
    let bare = bare_decimals("a 0.5 b 1.25<!--s:x-->", 0, &[(8, 22)]);
    assert_eq!(bare, vec!["0.5 b 1.2".to_string()]);
}
