//! `scripts/check-layers` on small trees: it passes a layered tree and
//! catches a cycle, an upward import and a cycle hidden behind a re-export,
//! while test modules and comments do not count.

mod common;
use common::{repo, TestResult};
use std::process::Command;

/// Writes `files` (path, text) under a fresh `src/` and runs the checker on it.
fn check(files: &[(&str, &str)]) -> Result<(bool, String), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    for (path, text) in files {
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

const LIB: (&str, &str) = ("lib.rs", "pub mod math;\npub mod graph;\n");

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
fn a_layered_tree_passes_and_comments_and_tests_do_not_count() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        ("math/mod.rs", "pub mod geometry;\n// see crate::graph::x /* not code\n"),
        (
            "math/geometry.rs",
            "pub struct Pose2;\nconst S: &str = \"crate::graph::Solver\";\n#[cfg(test)]\nmod tests {\n    use crate::graph::Solver;\n}\n",
        ),
        ("graph/mod.rs", "use crate::math::geometry::Pose2;\npub struct Solver;\n"),
    ])?;
    assert!(ok, "{text}");
    Ok(())
}

#[test]
fn an_upward_import_is_a_violation() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        ("math/mod.rs", "use crate::graph::Solver;\n"),
        ("graph/mod.rs", "pub struct Solver;\n"),
    ])?;
    assert!(
        !ok && text.contains("layer violation: math uses graph"),
        "{text}"
    );
    Ok(())
}

#[test]
fn a_cycle_inside_a_layer_is_found_through_re_exports() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        (
            "math/mod.rs",
            "mod a;\nmod b;\npub use a::A;\npub use b::B;\n",
        ),
        ("math/a.rs", "use crate::math::B;\npub struct A;\n"),
        ("math/b.rs", "use super::A;\npub struct B;\n"),
        ("graph/mod.rs", ""),
    ])?;
    assert!(
        !ok && text.contains("import cycle: math/a, math/b"),
        "{text}"
    );
    // The re-exports alone are no cycle: mod.rs names its children.
    let (ok, text) = check(&[
        LIB,
        ("math/mod.rs", "mod a;\npub use a::A;\n"),
        ("math/a.rs", "pub struct A;\n"),
        ("graph/mod.rs", ""),
    ])?;
    assert!(ok, "{text}");
    Ok(())
}

#[test]
fn a_byte_raw_string_does_not_hide_the_code_after_it() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        (
            "math/mod.rs",
            "const P: &[u8] = br\"C:\\\";\nuse crate::graph::Solver;\n",
        ),
        ("graph/mod.rs", "pub struct Solver;\n"),
    ])?;
    assert!(
        !ok && text.contains("layer violation: math uses graph"),
        "{text}"
    );
    Ok(())
}

#[test]
fn a_parent_calling_its_child_by_name_closes_a_cycle() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        (
            "math/mod.rs",
            "mod a;\npub fn helper() {}\nfn f() {\n    a::g();\n}\n",
        ),
        ("math/a.rs", "pub fn g() {\n    super::helper();\n}\n"),
        ("graph/mod.rs", ""),
    ])?;
    assert!(!ok && text.contains("import cycle: math, math/a"), "{text}");
    Ok(())
}

#[test]
fn glob_re_exports_are_refused() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        ("math/mod.rs", "mod a;\npub use a::*;\n"),
        ("math/a.rs", "pub struct A;\n"),
        ("graph/mod.rs", ""),
    ])?;
    assert!(!ok && text.contains("glob re-export in math"), "{text}");
    Ok(())
}

#[test]
fn a_restricted_re_export_is_followed() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        (
            "math/mod.rs",
            "mod a;\nmod b;\npub(in crate::math) use a::A;\n",
        ),
        ("math/a.rs", "use super::b::B;\npub struct A;\n"),
        ("math/b.rs", "use crate::math::A;\npub struct B;\n"),
        ("graph/mod.rs", ""),
    ])?;
    assert!(
        !ok && text.contains("import cycle: math/a, math/b"),
        "{text}"
    );
    Ok(())
}

#[test]
fn a_layer_may_not_reach_its_own_item_through_a_higher_re_export() -> TestResult {
    let (ok, text) = check(&[
        LIB,
        ("math/mod.rs", "pub mod geometry;\npub mod other;\n"),
        ("math/geometry.rs", "pub struct Pose2;\n"),
        ("math/other.rs", "use crate::graph::Pose2;\n"),
        ("graph/mod.rs", "pub use crate::math::geometry::Pose2;\n"),
    ])?;
    assert!(
        !ok && text.contains("layer violation: math/other uses graph"),
        "{text}"
    );
    Ok(())
}
