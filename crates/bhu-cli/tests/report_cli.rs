//! `bhu report` on a loop run of the fixture dataset: one self-contained HTML file (nothing
//! fetched from the network) that renders in a real headless browser without script errors, and
//! whose frame slider changes the frame shown (the page's `#selftest`). A screenshot is kept in
//! the target folder. Without a `chromium` on the PATH the browser half is skipped with a note,
//! unless `BHU_REQUIRE_BROWSER=1` (CI sets it) makes that a failure.

mod common;
use common::{fails, ok, tmp};
use std::process::Command;

/// The text of `<pre id="ID">` in a DOM dump.
fn pre<'a>(dom: &'a str, id: &str) -> &'a str {
    dom.split(&format!(r#"<pre id="{id}">"#))
        .nth(1)
        .unwrap_or("")
        .split("</pre>")
        .next()
        .unwrap_or("")
}

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

#[test]
fn report_is_self_contained_and_its_slider_works_in_a_browser() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let perc = common::tiny_perception_run(&dir.path().join("perc"), 5);
    let config = common::write(dir.path(), "loop.toml", common::TINY_LOOP);
    let out = dir.path().join("out");
    ok(
        &[
            "run",
            "--config",
            config.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--perception",
            perc.to_str().unwrap(),
            "--policy",
            "random",
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    let html = dir.path().join("report.html");
    let said = ok(
        &[
            "report",
            out.to_str().unwrap(),
            "--out",
            html.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(said.contains("8 frames"), "{said}");
    let page = std::fs::read_to_string(&html).unwrap();
    // Self-contained: no external resource of any kind.
    for external in [
        "src=\"http",
        "href=\"http",
        "<link",
        "src=\"/",
        "url(http",
        "import ",
    ] {
        assert!(!page.contains(external), "the page refers to {external:?}");
    }
    assert!(
        page.matches("data:image/png;base64,").count() >= 4,
        "BEV pictures inline"
    );
    assert!(
        page.matches("data:image/jpeg;base64,").count() >= 2,
        "UAV views inline"
    );
    fails(
        &["report", dir.path().to_str().unwrap()],
        dir.path(),
        &["not a `bhu run` output folder"],
    );

    let Some(browser) = chromium() else {
        assert!(
            std::env::var("BHU_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "BHU_REQUIRE_BROWSER=1 but no chromium on the PATH"
        );
        eprintln!("note: no chromium on the PATH: the browser check of the report was skipped (apt-get install chromium)");
        return;
    };
    let url = format!("file://{}", html.display());
    let common_args = [
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
    ];
    let dom = Command::new(browser)
        .args(common_args)
        .arg("--dump-dom")
        .arg(format!("{url}#selftest"))
        .output()
        .unwrap();
    assert!(
        dom.status.success(),
        "{browser} failed: {}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.contains(r#"<pre id="errors"></pre>"#),
        "script errors in the page: {}",
        pre(&dom, "errors")
    );
    assert!(
        dom.contains(r#"<pre id="selftest">SELFTEST PASS</pre>"#),
        "the page's self-test did not pass: {}",
        pre(&dom, "selftest")
    );
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-screenshot.png");
    let _ = std::fs::remove_file(&shot);
    let s = Command::new(browser)
        .args(common_args)
        .arg("--window-size=1400,1500")
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    assert!(s.status.success());
    let png = std::fs::read(&shot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    eprintln!("screenshot: {}", shot.display());
}
