//! What a reader of a study sees: one colour per method in every figure
//! (read back from the SVGs) and in the recording (read back by `eusbsp
//! inspect`); `report.html` built from the study's files, rebuilt the same
//! by `eusbsp report`, and rendered in headless Chromium with every figure
//! loaded.

use crate::common;
use common::{edited_toml, repo, TestResult};

use eusbsp::viz::style::Palette;
use std::collections::{BTreeMap, BTreeSet};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The study's methods, in its order (their colours' order).
const METHODS: [&str; 4] = ["jlp-bsp-r2", "weu-r2", "jlp-latest", "weu"];

/// The default planning study, shortened to 4 steps and 2 runs, with two
/// planning and two inference methods, run once by the binary for every
/// test here; its results folder.
fn study() -> &'static Path {
    static OUT: OnceLock<PathBuf> = OnceLock::new();
    OUT.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-study");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("short.toml");
        edited_toml(
            &repo("experiments/sim-planning-multi-object.toml"),
            &file,
            |t| {
                let world = t["world"].as_table_mut().unwrap();
                world.insert("trajectory".into(), vec!["forward*4"].into());
                let study: toml::Table = toml::from_str(
                    "runs = 2\nseed = 3\nsteps = 4\nplanner = { kind = \"myopic\", samples = 2 }\n\
                     methods = [{ kind = \"jlp-bsp\", reward = \"r2\" }, { kind = \"weu-bsp\" }, \
                     { kind = \"jlp\", form = \"latest\" }, { kind = \"weu\" }]\n",
                )
                .unwrap();
                t.insert("study".into(), study.into());
            },
        )
        .unwrap();
        let out = dir.join("out");
        let run = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "eusbsp run failed: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        out
    })
}

fn names_with(dir: &Path, extension: &str) -> Result<Vec<String>, Box<dyn Error>> {
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let name = e?.file_name().to_string_lossy().into_owned();
        if name.ends_with(extension) {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// The value of attribute `name` in one SVG element's text.
fn attribute<'a>(element: &'a str, name: &str) -> Option<&'a str> {
    let start = element.find(&format!(" {name}=\""))? + name.len() + 3;
    let end = element[start..].find('"')? + start;
    Some(&element[start..end])
}

/// The colour of the legend entry of each label in an SVG written by
/// plotters: the fill (or stroke) of the glyph drawn just before the text.
fn legend_colours(svg: &str) -> BTreeMap<String, String> {
    let elements: Vec<&str> = svg.split('<').collect();
    let mut found = BTreeMap::new();
    for (i, e) in elements.iter().enumerate() {
        let Some(rest) = e.strip_prefix("text ") else {
            continue;
        };
        let Some(label) = rest.split_once('>').map(|(_, t)| t.trim()) else {
            continue;
        };
        // The glyph before the text: skip the closing tags in between.
        let glyph = elements[..i]
            .iter()
            .rev()
            .find(|g| !g.starts_with('/') && !g.trim().is_empty());
        let colour = glyph.and_then(|g| {
            [attribute(g, "fill"), attribute(g, "stroke")]
                .into_iter()
                .flatten()
                .find(|c| c.starts_with('#'))
        });
        if let Some(c) = colour {
            found.insert(label.to_string(), c.to_ascii_lowercase());
        }
    }
    found
}

fn is_grey(hex: &str) -> bool {
    let channel = |i: usize| hex.get(i..i + 2);
    hex.len() >= 7 && channel(1) == channel(3) && channel(3) == channel(5)
}

#[test]
fn a_method_has_one_colour_in_every_figure_and_in_the_recording() -> TestResult {
    let out = study();
    let mut palette = Palette::new(&METHODS);
    let expected: BTreeMap<&str, String> = METHODS
        .iter()
        .map(|m| (*m, palette.colour(m).hex()))
        .collect();
    let svgs = names_with(out, ".svg")?;
    let pngs = names_with(out, ".png")?;
    assert_eq!(
        svgs.iter()
            .map(|s| s.replace(".svg", ""))
            .collect::<Vec<_>>(),
        pngs.iter()
            .map(|s| s.replace(".png", ""))
            .collect::<Vec<_>>(),
        "an SVG beside every PNG"
    );
    let mut seen: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    for name in &svgs {
        let svg = std::fs::read_to_string(out.join(name))?;
        assert!(
            svg.starts_with("<svg") || svg.starts_with("<?xml"),
            "{name}"
        );
        for (label, colour) in legend_colours(&svg) {
            if let Some(m) = METHODS.iter().find(|m| **m == label) {
                // Beside the legend's glyph, the data are drawn in it too.
                assert!(
                    svg.to_ascii_lowercase().matches(&colour).count() > 2,
                    "{name}: {label}'s colour {colour} is only in the legend"
                );
                seen.entry(m).or_default().insert(colour);
            }
        }
    }
    for m in METHODS {
        let colours = seen.get(m).ok_or(format!("{m} is in no figure's legend"))?;
        assert_eq!(
            colours,
            &BTreeSet::from([expected[m].clone()]),
            "{m}: one colour in every figure"
        );
    }
    // The recording: every entity of a method is drawn in its colour or in
    // a data layer's grey, and some in its colour.
    let inspect = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .args(["inspect", "--json"])
        .arg(out.join("run-3.rrd"))
        .output()?;
    assert!(inspect.status.success());
    let summary: serde_json::Value = serde_json::from_slice(&inspect.stdout)?;
    let entities = summary["entities"].as_object().ok_or("no entities")?;
    for m in METHODS {
        let mut in_colour = 0;
        for (path, entity) in entities {
            let of_method = ["world", "metrics", "classification"]
                .iter()
                .any(|root| path.starts_with(&format!("{root}/{m}/")));
            if !of_method {
                continue;
            }
            for c in entity["colours"].as_array().ok_or("no colours")? {
                let c = c.as_str().ok_or("colour")?;
                if c == expected[m] {
                    in_colour += 1;
                } else {
                    assert!(is_grey(c), "{path}: {c} is neither {m}'s colour nor a grey");
                }
            }
        }
        assert!(in_colour > 0, "no entity of {m} is in its colour");
    }
    // Ground truth is grey.
    for (path, entity) in entities {
        if path.starts_with("world/ground_truth/") {
            for c in entity["colours"].as_array().ok_or("no colours")? {
                assert!(is_grey(c.as_str().ok_or("colour")?), "{path}: {c}");
            }
        }
    }
    Ok(())
}

/// The `src` of every `<img>` of a page.
fn image_sources(html: &str) -> Vec<String> {
    html.split("<img ")
        .skip(1)
        .filter_map(|e| attribute(&format!(" {e}"), "src").map(str::to_string))
        .collect()
}

#[test]
fn the_report_shows_the_study_and_rebuilds_from_its_files() -> TestResult {
    let out = study();
    let html = std::fs::read_to_string(out.join("report.html"))?;
    // Self-contained and static: no script, nothing fetched.
    for banned in ["<script", "http://", "https://", "@import"] {
        assert!(!html.contains(banned), "report.html holds {banned}");
    }
    // The final metrics: each method's last step of summary.csv, mean ± σ.
    let (header, rows) = common::csv_without_timing(&out.join("summary.csv"))?;
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    for m in METHODS {
        let last = rows.iter().rfind(|r| r[col("method")] == m).unwrap();
        let mean: f64 = last[col("msde_mean")].parse()?;
        let std: f64 = last[col("msde_std")].parse()?;
        let cell = format!("{mean:.4} ± {std:.4}");
        assert!(html.contains(&cell), "{m}: {cell} not in the table");
    }
    // Paired differences: one row per pair of methods.
    assert_eq!(html.matches("jlp-bsp-r2 − weu-r2").count(), 1);
    // Every figure shown, every SVG, CSV and recording linked.
    let shown = image_sources(&html);
    let mut sorted = shown.clone();
    sorted.sort();
    assert_eq!(sorted, names_with(out, ".png")?, "every PNG shown once");
    assert_eq!(shown[0], "msde.png", "the study's curves first: {shown:?}");
    for name in names_with(out, ".svg")?
        .into_iter()
        .chain(names_with(out, ".csv")?)
        .chain(names_with(out, ".rrd")?)
    {
        assert!(
            html.contains(&format!("href=\"{name}\"")),
            "{name} not linked"
        );
    }
    let command = format!("rerun {}/run-3.rrd", out.display());
    assert!(html.contains(&command), "the command to open the recording");
    // Provenance and configuration.
    assert!(html.contains(env!("CARGO_PKG_VERSION")));
    assert!(
        html.contains("<td style=\"text-align:left\">3, 4</td>"),
        "the seeds"
    );
    assert!(html.contains("name = &quot;sim-planning-multi-object&quot;"));
    let provenance: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("provenance.json"))?)?;
    assert_eq!(provenance["seeds"], serde_json::json!([3, 4]));
    assert!(provenance["seconds"].as_f64().ok_or("seconds")? > 0.0);

    // `eusbsp report` rebuilds the same page from the files, leaving out
    // what an earlier run left in the folder. On a copy: the other tests
    // read this folder meanwhile.
    let copy = tempfile::tempdir()?;
    for e in std::fs::read_dir(out)? {
        let e = e?;
        if e.file_name() != "report.html" {
            std::fs::copy(e.path(), copy.path().join(e.file_name()))?;
        }
    }
    std::fs::write(copy.path().join("run-9.rrd"), b"an earlier run's")?;
    std::fs::write(copy.path().join("old-figure.png"), b"an earlier run's")?;
    let rebuilt = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .arg("report")
        .arg(copy.path())
        .output()?;
    assert!(
        rebuilt.status.success(),
        "{}",
        String::from_utf8_lossy(&rebuilt.stderr)
    );
    let page = std::fs::read_to_string(copy.path().join("report.html"))?;
    assert_eq!(
        page.replace(
            &copy.path().display().to_string(),
            &out.display().to_string()
        ),
        html
    );

    // A folder that is not there: one line naming it.
    let missing = out.join("no-such-study");
    let failed = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .arg("report")
        .arg(&missing)
        .output()?;
    assert!(!failed.status.success());
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(
        stderr.contains("no-such-study") && stderr.trim().lines().count() == 1,
        "{stderr}"
    );
    Ok(())
}

/// Each request a server answered: its path and status.
type RequestLog = std::sync::Arc<std::sync::Mutex<Vec<(String, u16)>>>;

/// Serves `dir` over HTTP on 127.0.0.1 (GET only), logging each request's
/// path and status, until the process ends.
fn serve(dir: PathBuf) -> Result<(u16, RequestLog), Box<dyn Error>> {
    use std::io::{BufRead, BufReader, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    let port = listener.local_addr()?.port();
    let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let served = log.clone();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let mut reader = BufReader::new(&stream);
            let mut request = String::new();
            if reader.read_line(&mut request).is_err() {
                continue;
            }
            // Read the headers to their end.
            let mut line = String::new();
            while reader.read_line(&mut line).is_ok_and(|n| n > 2) {
                line.clear();
            }
            let path = request.split_whitespace().nth(1).unwrap_or("/").to_string();
            let name = path.trim_start_matches('/').split('?').next().unwrap_or("");
            let file = dir.join(name);
            let (status, body) = match std::fs::read(&file) {
                Ok(b) if !name.contains("..") && file.is_file() => (200, b),
                _ => (404, b"not found".to_vec()),
            };
            let kind = match name.rsplit('.').next() {
                Some("html") => "text/html; charset=utf-8",
                Some("png") => "image/png",
                Some("svg") => "image/svg+xml",
                _ => "application/octet-stream",
            };
            served.lock().unwrap().push((path, status));
            let mut stream = &stream;
            let _ = write!(
                stream,
                "HTTP/1.1 {status} OK\r\nContent-Type: {kind}\r\nContent-Length: {}\r\n\
                 Connection: close\r\n\r\n",
                body.len()
            );
            let _ = stream.write_all(&body);
        }
    });
    Ok((port, log))
}

#[test]
#[ignore = "needs Debian's chromium (scripts/debian-packages.txt; scripts/test installs it)"]
fn the_report_renders_in_chromium_with_every_figure() -> TestResult {
    let out = study();
    let chromium = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .ok_or("no chromium on PATH: install Debian's chromium (scripts/test does)")?;
    let (port, log) = serve(out.to_path_buf())?;
    let profile = tempfile::tempdir()?;
    let shot = profile.path().join("report.png");
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--window-size=1200,2000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("http://127.0.0.1:{port}/report.html"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let started = std::time::Instant::now();
    while child.try_wait()?.is_none() {
        if started.elapsed() > std::time::Duration::from_secs(120) {
            child.kill()?;
            return Err("chromium did not finish in 120 s".into());
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // Every figure was fetched and found; nothing else was missing.
    let html = std::fs::read_to_string(out.join("report.html"))?;
    let requests = log.lock().map_err(|_| "log")?.clone();
    for src in image_sources(&html) {
        assert!(
            requests
                .iter()
                .any(|(p, s)| *p == format!("/{src}") && *s == 200),
            "{src} was not loaded: {requests:?}"
        );
    }
    let missing: Vec<_> = requests
        .iter()
        .filter(|(p, s)| *s != 200 && p != "/favicon.ico")
        .collect();
    assert!(missing.is_empty(), "not found: {missing:?}");
    // The screenshot is not blank, and the first figure's method colours
    // are on it: the images were decoded and drawn.
    let image = image::open(&shot)?.to_rgb8();
    let total = image.pixels().len() as f64;
    let inked = image
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c < 200))
        .count() as f64;
    assert!(
        inked / total > 0.02,
        "the page is blank: {:.4} inked",
        inked / total
    );
    let mut palette = Palette::new(&METHODS);
    for m in METHODS {
        let c = palette.colour(m).rgb();
        let near = image
            .pixels()
            .filter(|p| (0..3).all(|i| p.0[i].abs_diff(c[i]) <= 3))
            .count();
        assert!(
            near > 100,
            "{m}'s colour {c:?} is not on the page ({near} pixels)"
        );
    }
    Ok(())
}

/// `eusbsp run` into a folder whose `report.html` a user wrote is refused
/// before the study runs: the page is kept and nothing else is written.
#[test]
fn run_refuses_a_foreign_report_before_running() -> TestResult {
    let dir = tempfile::tempdir()?;
    let page = dir.path().join("report.html");
    std::fs::write(&page, "<html>my own notes</html>")?;
    let out = Command::new(env!("CARGO_BIN_EXE_eusbsp"))
        .arg("run")
        .arg(study().join("study.toml"))
        .arg("--out")
        .arg(dir.path())
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("not written by eusbsp"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&page)?, "<html>my own notes</html>");
    assert_eq!(names_with(dir.path(), "")?, ["report.html"]);
    Ok(())
}

/// `eusbsp report DIR` on a folder a user has touched: a hand-written
/// `report.html` is refused and kept; a corrupt `provenance.json` is shown
/// as such in a report still made; a huge stray file is not read; a binary
/// file under the study copy's name is one error naming it.
#[test]
fn the_report_survives_a_folder_a_user_has_touched() -> TestResult {
    let dir = tempfile::tempdir()?;
    for entry in std::fs::read_dir(study())? {
        let entry = entry?;
        if entry.file_type()?.is_file() {
            std::fs::copy(entry.path(), dir.path().join(entry.file_name()))?;
        }
    }
    let report = |d: &Path| {
        Command::new(env!("CARGO_BIN_EXE_eusbsp"))
            .arg("report")
            .arg(d)
            .output()
    };
    let page = dir.path().join("report.html");
    std::fs::write(&page, "<html>my own notes</html>")?;
    let out = report(dir.path())?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("not written by eusbsp"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&page)?, "<html>my own notes</html>");
    std::fs::remove_file(&page)?;
    std::fs::write(dir.path().join("provenance.json"), "{ not json")?;
    std::fs::File::create(dir.path().join("huge.bin"))?.set_len(1 << 30)?;
    let out = report(dir.path())?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(&page)?;
    assert!(
        html.contains("cannot be read"),
        "the corrupt provenance is not shown"
    );
    // Made by eusbsp: the next report replaces it.
    assert!(report(dir.path())?.status.success());
    std::fs::write(dir.path().join("study.toml"), [0xff, 0xfe, 0x00, 0x01])?;
    let out = report(dir.path())?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("study.toml"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    Ok(())
}
