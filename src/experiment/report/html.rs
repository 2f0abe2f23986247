//! `report.html`: one page per study, built from the files of its folder
//! alone (so `eusbsp report DIR` rebuilds it): the configuration, the final
//! metrics per method (mean ± σ) with the paired differences, every figure,
//! links to the CSV files, logs and recordings with the command that opens
//! them, and the provenance. Self-contained: figures beside it, styles
//! inline, no script, no network.

use super::provenance::Provenance;
use crate::experiment::paths::{PAIRED_CSV, SUMMARY_CSV};
use crate::fs::write_atomic;
use crate::viz::style::Palette;
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The file a study's final table is kept in for its report.
pub const FINAL_TABLE: &str = "final-table.txt";
/// The copy of the study file a run keeps beside its results.
pub const STUDY_COPY: &str = "study.toml";
/// The report's file name.
pub const REPORT: &str = "report.html";

/// A CSV file read as text cells under its header.
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn read(path: &Path) -> Result<Table> {
        let text = shown_text(path)?;
        let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
        let bad = |e: csv::Error| Error::File {
            path: path.to_path_buf(),
            message: match e.position() {
                Some(p) => format!("line {}: not a CSV row: {e}", p.line()),
                None => format!("not a CSV file: {e}"),
            },
        };
        let header = reader
            .headers()
            .map_err(bad)?
            .iter()
            .map(str::to_string)
            .collect();
        let rows = reader
            .records()
            .map(|r| r.map(|r| r.iter().map(str::to_string).collect()))
            .collect::<std::result::Result<_, _>>()
            .map_err(bad)?;
        Ok(Table { header, rows })
    }

    fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The value of `name` in `row`, as a number (NaN when empty).
    fn number(&self, row: &[String], name: &str, path: &Path, line: usize) -> Result<f64> {
        let i = self.column(name).ok_or_else(|| Error::File {
            path: path.to_path_buf(),
            message: format!("no column `{name}`"),
        })?;
        let cell = row.get(i).map(String::as_str).unwrap_or("");
        if cell.is_empty() {
            return Ok(f64::NAN);
        }
        cell.parse().map_err(|_| Error::File {
            path: path.to_path_buf(),
            message: format!("line {line}: `{name}` is `{cell}`, expected a number"),
        })
    }
}

/// Text made safe inside HTML.
fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&#39;"),
            c => s.push(c),
        }
    }
    s
}

/// A file name as a relative link (percent-encoding what a URL may not hold).
fn href(name: &str) -> String {
    let mut s = String::new();
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
            s.push(char::from(b));
        } else {
            let _ = write!(s, "%{b:02X}");
        }
    }
    s
}

/// A link to the file `name` beside the report.
fn link(name: &str) -> String {
    format!("<a href=\"{}\">{}</a>", href(name), escape(name))
}

/// List items linking the files of `names` that end with `suffix`.
fn list_items(names: &[String], suffix: &str) -> Vec<String> {
    names
        .iter()
        .filter(|n| n.ends_with(suffix))
        .map(|n| format!("<li>{}</li>", link(n)))
        .collect()
}

fn number(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "—".into()
    }
}

/// The most bytes of one file the report reads (a table, the study file):
/// a stray huge file is named, not loaded.
const MAX_SHOWN_BYTES: u64 = 16 << 20;

/// The text of a file the report shows, or an error naming it when it is
/// larger than [`MAX_SHOWN_BYTES`] or not UTF-8 text (a binary file put
/// there under a table's name).
fn shown_text(path: &Path) -> Result<String> {
    let size = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if size > MAX_SHOWN_BYTES {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: format!(
                "{size} bytes, more than the report reads ({} MiB): not one of the study's files?",
                MAX_SHOWN_BYTES >> 20
            ),
        });
    }
    crate::fs::read_text(path)
}

/// Marks a page as eusbsp's report, which `report` may replace; any other
/// `report.html` is the user's and is refused.
const GENERATOR: &str = "<meta name=\"generator\" content=\"eusbsp\">";

/// The files of `dir` (names), sorted.
fn listing(dir: &Path) -> Result<Vec<String>> {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        if entry.file_type().map_err(|e| Error::io(dir, e))?.is_file() {
            if let Some(name) = entry.file_name().to_str() {
                names.push(name.to_string());
            }
        }
    }
    names.sort_by_key(|n| natural_key(n));
    Ok(names)
}

/// Sorts `run-10` after `run-9`.
fn natural_key(name: &str) -> Vec<(String, u64)> {
    let mut parts = Vec::new();
    let mut text = String::new();
    let mut digits = String::new();
    for c in name.chars() {
        if c.is_ascii_digit() {
            digits.push(c);
        } else {
            if !digits.is_empty() {
                parts.push((
                    std::mem::take(&mut text),
                    digits.parse().unwrap_or(u64::MAX),
                ));
                digits.clear();
            }
            text.push(c);
        }
    }
    parts.push((text, digits.parse().unwrap_or(0)));
    parts
}

/// Figures first by what they summarise: the study's curves, then maps,
/// then the per-run details.
fn figure_rank(name: &str) -> usize {
    const ORDER: [&str; 8] = [
        "msde",
        "metrics",
        "alpha-sweep",
        "subsampling",
        "final-probabilities",
        "trajectories",
        "tracks",
        "components",
    ];
    ORDER
        .iter()
        .position(|p| name.starts_with(p))
        .unwrap_or(ORDER.len())
}

/// The closed-loop studies' table: each method's last step in
/// `summary.csv`, the method's colour beside its name.
fn summary_table(path: &Path, palette: &mut Palette) -> Result<String> {
    let table = Table::read(path)?;
    let Some(method) = table.column("method") else {
        return Ok(String::new());
    };
    // Other kinds' summaries have other columns: their printed table is shown.
    let needed = [
        "runs",
        "msde_mean",
        "msde_std",
        "entropy_sum_mean",
        "entropy_sum_std",
        "step_seconds_median",
    ];
    if needed.iter().any(|c| table.column(c).is_none()) {
        return Ok(String::new());
    }
    // Last row per method, and its step times, in the file's order.
    let mut order: Vec<(String, usize, Vec<f64>)> = Vec::new();
    for (i, row) in table.rows.iter().enumerate() {
        let name = row.get(method).cloned().unwrap_or_default();
        let time = table.number(row, "step_seconds_median", path, i + 2)?;
        match order.iter_mut().find(|(m, _, _)| *m == name) {
            Some(entry) => {
                entry.1 = i;
                entry.2.push(time);
            }
            None => order.push((name, i, vec![time])),
        }
    }
    let mut s = String::from(
        "<table><thead><tr><th>method</th><th>runs</th><th>final MSDE (mean ± σ)</th>\
         <th>final ΣH(λ) (mean ± σ)</th><th>step, median (ms)</th></tr></thead><tbody>\n",
    );
    for (name, last, mut times) in order {
        let row = &table.rows[last];
        let line = last + 2;
        let get = |c: &str| table.number(row, c, path, line);
        let time = crate::experiment::study::stats::median(&mut times);
        let runs = get("runs")?;
        // One run has no spread to show.
        let spread = |v: f64, digits: usize| {
            if runs >= 2.0 {
                format!(" ± {}", number(v, digits))
            } else {
                String::new()
            }
        };
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}{}</td><td>{}{}</td><td>{}</td></tr>",
            swatch(palette, &name),
            number(runs, 0),
            number(get("msde_mean")?, 4),
            spread(get("msde_std")?, 4),
            number(get("entropy_sum_mean")?, 3),
            spread(get("entropy_sum_std")?, 3),
            number(time * 1e3, 1),
        );
    }
    s.push_str("</tbody></table>\n");
    Ok(s)
}

/// A method's name with its colour, as in the figures.
fn swatch(palette: &mut Palette, method: &str) -> String {
    format!(
        "<span class=\"swatch\" style=\"background:{}\"></span>{}",
        palette.colour(method).hex(),
        escape(method)
    )
}

/// One row of the paired table: the pair (with its scope), its count of
/// samples, and per metric its cell.
type PairCells = (String, String, Vec<(String, String)>);

/// `paired.csv` ([`crate::experiment::study::PairedRow`], every study
/// kind): the differences with their 95 % bootstrap intervals, one row per
/// pair of methods and scope; intervals that exclude 0 in bold. A file
/// without those columns (an older release's) is linked, not tabled.
fn paired_table(path: &Path) -> Result<String> {
    let table = Table::read(path)?;
    let columns = [
        "scope", "metric", "method", "baseline", "samples", "mean", "low", "high",
    ];
    if columns.iter().any(|c| table.column(c).is_none()) {
        return Ok(String::new());
    }
    let text = |row: &[String], c: &str| {
        table
            .column(c)
            .and_then(|i| row.get(i))
            .cloned()
            .unwrap_or_default()
    };
    // The pair (with its α or scope) → runs and, per metric, the cell.
    let mut metrics: Vec<String> = Vec::new();
    let mut pairs: Vec<PairCells> = Vec::new();
    for (i, row) in table.rows.iter().enumerate() {
        let line = i + 2;
        let (mean, low, high) = (
            table.number(row, "mean", path, line)?,
            table.number(row, "low", path, line)?,
            table.number(row, "high", path, line)?,
        );
        let count = text(row, "samples");
        // A single pair of runs has no interval (the bootstrap's collapses).
        let cell = if count.parse::<usize>().is_ok_and(|n| n < 2) {
            format!("{} (one run: no interval)", number(mean, 4))
        } else if low > 0.0 || high < 0.0 {
            format!(
                "<b>{} [{}, {}]</b>",
                number(mean, 4),
                number(low, 4),
                number(high, 4)
            )
        } else {
            format!(
                "{} [{}, {}]",
                number(mean, 4),
                number(low, 4),
                number(high, 4)
            )
        };
        let metric = text(row, "metric");
        if !metrics.contains(&metric) {
            metrics.push(metric.clone());
        }
        let mut key = format!(
            "{} − {}",
            escape(&text(row, "method")),
            escape(&text(row, "baseline"))
        );
        let scope = text(row, "scope");
        if !scope.is_empty() {
            let _ = write!(key, " ({})", escape(&scope.replace("alpha=", "α = ")));
        }
        match pairs.iter_mut().find(|(k, _, _)| *k == key) {
            Some((_, _, cells)) => cells.push((metric, cell)),
            None => pairs.push((key, count, vec![(metric, cell)])),
        }
    }
    if pairs.is_empty() {
        return Ok(String::new());
    }
    let title = |m: &str| match m {
        "msde" => "Δ final MSDE".to_string(),
        "entropy_sum" => "Δ final ΣH(λ)".to_string(),
        other => format!("Δ {}", escape(other)),
    };
    let mut s = String::from("<table><thead><tr><th>method − baseline</th><th>samples</th>");
    for m in &metrics {
        let _ = write!(s, "<th>{} (mean [95 %])</th>", title(m));
    }
    s.push_str("</tr></thead><tbody>\n");
    for (key, count, cells) in &pairs {
        let _ = write!(s, "<tr><td>{key}</td><td>{}</td>", escape(count));
        for m in &metrics {
            let cell = cells
                .iter()
                .find(|(k, _)| k == m)
                .map_or("—", |(_, c)| c.as_str());
            let _ = write!(s, "<td>{cell}</td>");
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody></table>\n");
    Ok(s)
}

const STYLE: &str = "body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;max-width:1150px;\
margin:24px auto;padding:0 16px;color:#222;line-height:1.4}\
h1{font-size:26px;margin-bottom:4px}h2{font-size:20px;margin-top:28px;border-bottom:1px solid #ddd}\
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:4px 10px;\
text-align:right}td:first-child,th:first-child{text-align:left}th{background:#f2f2f2}\
pre{background:#f7f7f7;border:1px solid #ddd;padding:8px;overflow-x:auto;font-size:13px}\
figure{margin:18px 0}figure img{max-width:100%;border:1px solid #eee}\
figcaption{font-size:14px;color:#555}.swatch{display:inline-block;width:14px;height:14px;\
margin-right:6px;vertical-align:-2px;border-radius:2px}code{font-size:14px}";

/// Refuses a `report.html` in `dir` that eusbsp did not write, which a
/// report would replace; `eusbsp run` asks before the study runs.
pub fn check_report_replaceable(dir: &Path) -> Result<()> {
    let path = dir.join(REPORT);
    if !path.exists() {
        return Ok(());
    }
    let ours = shown_text(&path)
        .map(|t| t.contains(GENERATOR) || t.contains(": eusbsp study report</title>"))
        .unwrap_or(false);
    if ours {
        return Ok(());
    }
    Err(Error::File {
        path,
        message: "exists and was not written by eusbsp: it would be replaced; move it away first"
            .into(),
    })
}

/// Writes `dir/report.html` from the files in `dir`; `shown_dir` is how the
/// folder is named in the commands it prints. Returns the report's path.
pub fn write_report(dir: &Path, shown_dir: &str) -> Result<PathBuf> {
    check_report_replaceable(dir)?;
    let path = dir.join(REPORT);
    // A corrupt provenance.json is shown as such; the rest of the report is
    // still made.
    let (provenance, provenance_error) = match Provenance::read(dir) {
        Ok(p) => (p, None),
        Err(e) => (None, Some(e.to_string())),
    };
    // The run's own files where it recorded them (an earlier run's may lie
    // beside them), else the folder's.
    let mut names = listing(dir)?;
    if let Some(p) = provenance.as_ref().filter(|p| !p.files.is_empty()) {
        names.retain(|n| {
            p.files.contains(n)
                || [FINAL_TABLE, STUDY_COPY, "provenance.json"].contains(&n.as_str())
        });
    }
    let study = provenance
        .as_ref()
        .map(|p| p.study.clone())
        .or_else(|| dir.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    let mut page = String::new();
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>{0}: eusbsp study report</title>{GENERATOR}<style>{STYLE}</style></head><body>\n\
         <h1>{0}</h1>\n",
        escape(&study)
    );
    if let Some(p) = &provenance {
        let _ = writeln!(
            page,
            "<p>{} study, {} run(s), made by eusbsp {}.</p>",
            escape(&p.kind),
            p.seeds.len(),
            escape(&p.crate_version)
        );
    }
    // The methods' colours, in the study's order: the summary's order.
    let mut palette = Palette::default();
    page.push_str("<h2 id=\"results\">Final metrics</h2>\n");
    let summary = dir.join(SUMMARY_CSV);
    let mut tabled = false;
    if names.iter().any(|n| n == SUMMARY_CSV) {
        let table = summary_table(&summary, &mut palette)?;
        tabled = !table.is_empty();
        page.push_str(&table);
    }
    if !tabled && names.iter().any(|n| n == FINAL_TABLE) {
        let text = shown_text(&dir.join(FINAL_TABLE))?;
        let _ = writeln!(page, "<pre>{}</pre>", escape(&text));
        tabled = true;
    }
    if !tabled {
        page.push_str("<p>No summary table in this folder.</p>\n");
    }
    if names.iter().any(|n| n == PAIRED_CSV) {
        let table = paired_table(&dir.join(PAIRED_CSV))?;
        if !table.is_empty() {
            page.push_str(
                "<h2 id=\"paired\">Paired differences</h2>\n<p>Per run (same seed: same \
                 start, noise and clouds), method − baseline (closed-loop studies: at the \
                 last step); 95 % percentile bootstrap intervals, in bold where they exclude \
                 0. ΣH of WEU (Shannon entropy of E(λ)) is not comparable with JLP's \
                 H(λ).</p>\n",
            );
            page.push_str(&table);
        }
    }
    page.push_str("<h2 id=\"figures\">Figures</h2>\n");
    let mut figures: Vec<&String> = names
        .iter()
        .filter(|n| n.ends_with(".png") || n.ends_with(".svg"))
        .filter(|n| {
            // One entry per figure: its PNG, or its SVG when alone.
            n.ends_with(".png") || !names.contains(&n.replace(".svg", ".png"))
        })
        .collect();
    figures.sort_by_key(|n| figure_rank(n));
    if figures.is_empty() {
        page.push_str("<p>No figures (was the plot font missing? see the run's warnings).</p>\n");
    }
    for name in figures {
        let svg = name.replace(".png", ".svg");
        let vector = if name.ends_with(".png") && names.contains(&svg) {
            format!(" · <a href=\"{}\">SVG</a>", href(&svg))
        } else {
            String::new()
        };
        let _ = writeln!(
            page,
            "<figure><img src=\"{0}\" alt=\"{1}\"><figcaption><a href=\"{0}\">{1}</a>{vector}\
             </figcaption></figure>",
            href(name),
            escape(name)
        );
    }
    page.push_str("<h2 id=\"files\">Data and recordings</h2>\n");
    let recordings: Vec<&String> = names.iter().filter(|n| n.ends_with(".rrd")).collect();
    if !recordings.is_empty() {
        let _ =
            writeln!(
            page,
            "<p>Open a recording in the Rerun viewer (<code>pip install rerun-sdk==0.36.3</code>, \
             the SDK's release):</p><pre>rerun {}</pre>",
            escape(&format!("{}/{}", shown_dir.trim_end_matches('/'), recordings[0]))
        );
        page.push_str("<p>Recordings: ");
        let links: Vec<String> = recordings.iter().map(|n| link(n)).collect();
        page.push_str(&links.join(", "));
        page.push_str("</p>\n");
    }
    let csvs = list_items(&names, ".csv");
    if !csvs.is_empty() {
        let _ = writeln!(page, "<p>CSV files:</p><ul>{}</ul>", csvs.join(""));
    }
    let logs = list_items(&names, ".jsonl");
    if !logs.is_empty() {
        let _ = writeln!(
            page,
            "<details><summary>{} measurement and posterior logs (JSON lines)</summary>\
             <ul>{}</ul></details>",
            logs.len(),
            logs.join("")
        );
    }
    page.push_str("<h2 id=\"provenance\">Provenance</h2>\n");
    match &provenance {
        Some(p) => {
            let seeds = match (p.seeds.first(), p.seeds.last()) {
                (Some(a), Some(b)) if p.seeds.len() > 2 => format!("{a} … {b} ({})", p.seeds.len()),
                _ => p
                    .seeds
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
            };
            let rows = [
                ("study", p.study.clone()),
                ("kind", p.kind.clone()),
                ("eusbsp", p.crate_version.clone()),
                (
                    "git commit",
                    p.git_commit.clone().unwrap_or_else(|| "not known".into()),
                ),
                ("command", p.command.join(" ")),
                (
                    "study file",
                    p.config_file
                        .clone()
                        .unwrap_or_else(|| "the embedded default".into()),
                ),
                ("seeds", seeds),
                ("started", p.started_utc.clone()),
                ("run time", format!("{:.1} s", p.seconds)),
                ("threads", p.threads.to_string()),
            ];
            page.push_str("<table><tbody>\n");
            for (k, v) in rows {
                let _ = writeln!(
                    page,
                    "<tr><th>{}</th><td style=\"text-align:left\">{}</td></tr>",
                    escape(k),
                    escape(&v)
                );
            }
            page.push_str("</tbody></table>\n");
        }
        None => match &provenance_error {
            Some(e) => {
                let _ = writeln!(
                    page,
                    "<p>The <code>provenance.json</code> of this folder cannot be read: {}</p>",
                    escape(e)
                );
            }
            None => page.push_str(
                "<p>No <code>provenance.json</code> in this folder: these results were written \
                 by a release without it.</p>\n",
            ),
        },
    }
    page.push_str("<h2 id=\"config\">Configuration</h2>\n");
    if names.iter().any(|n| n == STUDY_COPY) {
        let text = shown_text(&dir.join(STUDY_COPY))?;
        let _ = writeln!(
            page,
            "<p>The study file as run (<a href=\"{0}\">{0}</a>):</p><pre>{1}</pre>",
            STUDY_COPY,
            escape(&text)
        );
    } else {
        page.push_str("<p>No copy of the study file in this folder.</p>\n");
    }
    page.push_str("</body></html>\n");
    write_atomic(&path, |w| std::io::Write::write_all(w, page.as_bytes()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_links_are_escaped_and_runs_sort_naturally() {
        assert_eq!(escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
        assert_eq!(href("run 1#.png"), "run%201%23.png");
        let mut names = vec!["run-10.rrd", "run-9.rrd", "run-1.rrd"];
        names.sort_by_key(|n| natural_key(n));
        assert_eq!(names, ["run-1.rrd", "run-9.rrd", "run-10.rrd"]);
        assert!(figure_rank("msde.png") < figure_rank("objects-weu-run-1.png"));
    }

    #[test]
    fn a_bad_summary_names_file_line_and_column(
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("summary.csv");
        std::fs::write(
            &path,
            "method,step,runs,msde_mean,msde_std,entropy_sum_mean,entropy_sum_std,\
             step_seconds_median\nweu,1,2,0.1,0.0,1,0,0.5\nweu,2,2,x,0.0,1,0,0.5\n",
        )?;
        let e = match write_report(dir.path(), "d") {
            Ok(_) => return Err("a bad summary.csv was accepted".into()),
            Err(e) => e.to_string(),
        };
        assert!(
            e.contains("summary.csv") && e.contains("line 3") && e.contains("msde_mean"),
            "{e}"
        );
        assert!(!dir.path().join(REPORT).exists(), "nothing half-written");
        Ok(())
    }
}
