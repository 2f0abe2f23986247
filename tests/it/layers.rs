//! `scripts/check-layers` on small trees: it passes a layered tree and
//! refuses upward imports and cycles however they are written (through
//! re-exports, child modules, names a `use` binds, test modules, doc links),
//! while plain comments and string literals do not count.

use crate::common;
use common::{repo, TestResult};
use std::process::Command;

const LIB: (&str, &str) = ("lib.rs", "pub mod math;\npub mod graph;\n");

/// Runs the checker on `files` (path under `src/`, text) beside [`LIB`]:
/// whether it passed, and what it printed.
fn check(files: &[(&str, &str)]) -> Result<(bool, String), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    for (path, text) in [LIB].iter().chain(files) {
        let path = dir.path().join("src").join(path);
        std::fs::create_dir_all(path.parent().ok_or("no parent")?)?;
        std::fs::write(path, text)?;
    }
    let out = Command::new("python3")
        .arg(repo("scripts/check-layers"))
        .args(["--src".as_ref(), dir.path().join("src").as_os_str()])
        .output()?;
    Ok((
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    ))
}

/// The checker refuses `files`, saying `why`.
fn refused(files: &[(&str, &str)], why: &str) -> TestResult {
    let (ok, text) = check(files)?;
    assert!(!ok && text.contains(why), "expected {why:?}:\n{text}");
    Ok(())
}

/// The checker passes `files`.
fn passes(files: &[(&str, &str)]) -> TestResult {
    let (ok, text) = check(files)?;
    assert!(ok, "{text}");
    Ok(())
}

#[test]
fn the_crate_itself_is_layered() -> TestResult {
    let out = Command::new("python3")
        .arg(repo("scripts/check-layers"))
        .output()?;
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("no cycle, layers one way"), "{text}");
    Ok(())
}

#[test]
fn a_layered_tree_passes_and_comments_and_strings_do_not_count() -> TestResult {
    passes(&[
        (
            "math/mod.rs",
            "pub mod geometry;\n// see crate::graph::x /* not code\n",
        ),
        (
            "math/geometry.rs",
            "pub struct Pose2;\nconst S: &str = \"crate::graph::Solver\";\n",
        ),
        (
            "graph/mod.rs",
            "use crate::math::geometry::Pose2;\npub struct Solver;\n",
        ),
    ])?;
    // A module re-exporting its own children is no cycle: they may use it.
    passes(&[
        ("math/mod.rs", "mod a;\npub use a::A;\npub fn helper() {}\n"),
        (
            "math/a.rs",
            "pub struct A;\nfn f() {\n    super::helper();\n}\n",
        ),
        ("graph/mod.rs", ""),
    ])
}

#[test]
fn an_upward_import_is_refused() -> TestResult {
    refused(
        &[
            ("math/mod.rs", "use crate::graph::Solver;\n"),
            ("graph/mod.rs", "pub struct Solver;\n"),
        ],
        "layer violation: math uses graph",
    )
}

#[test]
fn a_byte_raw_string_does_not_hide_the_code_after_it() -> TestResult {
    refused(
        &[
            (
                "math/mod.rs",
                "const P: &[u8] = br\"C:\\\";\nuse crate::graph::Solver;\n",
            ),
            ("graph/mod.rs", "pub struct Solver;\n"),
        ],
        "layer violation: math uses graph",
    )
}

#[test]
fn a_layer_may_not_reach_its_own_item_through_a_higher_re_export() -> TestResult {
    refused(
        &[
            ("math/mod.rs", "pub mod geometry;\npub mod other;\n"),
            ("math/geometry.rs", "pub struct Pose2;\n"),
            ("math/other.rs", "use crate::graph::Pose2;\n"),
            ("graph/mod.rs", "pub use crate::math::geometry::Pose2;\n"),
        ],
        "layer violation: math/other uses graph",
    )
}

#[test]
fn a_cycle_is_found_through_re_exports() -> TestResult {
    refused(
        &[
            (
                "math/mod.rs",
                "mod a;\nmod b;\npub use a::A;\npub use b::B;\n",
            ),
            ("math/a.rs", "use crate::math::B;\npub struct A;\n"),
            ("math/b.rs", "use super::A;\npub struct B;\n"),
            ("graph/mod.rs", ""),
        ],
        "import cycle: math/a, math/b",
    )?;
    // … restricted ones too.
    refused(
        &[
            (
                "math/mod.rs",
                "mod a;\nmod b;\npub(in crate::math) use a::A;\n",
            ),
            ("math/a.rs", "use super::b::B;\npub struct A;\n"),
            ("math/b.rs", "use crate::math::A;\npub struct B;\n"),
            ("graph/mod.rs", ""),
        ],
        "import cycle: math/a, math/b",
    )
}

#[test]
fn a_parent_calling_its_child_by_name_closes_a_cycle() -> TestResult {
    refused(
        &[
            (
                "math/mod.rs",
                "mod a;\npub fn helper() {}\nfn f() {\n    a::g();\n}\n",
            ),
            ("math/a.rs", "pub fn g() {\n    super::helper();\n}\n"),
            ("graph/mod.rs", ""),
        ],
        "import cycle: math, math/a",
    )
}

#[test]
fn glob_re_exports_are_refused() -> TestResult {
    refused(
        &[
            ("math/mod.rs", "mod a;\npub use a::*;\n"),
            ("math/a.rs", "pub struct A;\n"),
            ("graph/mod.rs", ""),
        ],
        "glob re-export in math",
    )
}

#[test]
fn test_modules_and_doc_links_are_held_to_the_rule() -> TestResult {
    refused(
        &[
            (
                "math/mod.rs",
                "pub struct Pose2;\n#[cfg(test)]\nmod tests {\n    use crate::graph::Solver;\n}\n",
            ),
            ("graph/mod.rs", "pub struct Solver;\n"),
        ],
        "layer violation: math uses graph",
    )?;
    refused(
        &[
            (
                "math/mod.rs",
                "//! Used by [`crate::graph::Solver`].\npub struct Pose2;\n",
            ),
            ("graph/mod.rs", "pub struct Solver;\n"),
        ],
        "layer violation: math uses graph",
    )
}
