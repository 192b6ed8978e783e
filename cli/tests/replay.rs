//! `fetchrl env replay` through the real binary: output shape and exit code 2 on bad scenarios.

use std::io::Write;
use std::process::{Command, Stdio};

fn fetchrl(args: &[&str], stdin: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fetchrl"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn fetchrl");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn replay_prints_one_line_per_state() {
    let scenario = r#"{"task":"slide","object_xy":[1.7,0.8],"goal":[2.0,0.8,0.41],"actions":[[0,0,0,0],[1,0,0,1]]}"#;
    let (code, out, err) = fetchrl(&["env", "replay", "-"], scenario);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for l in &lines {
        assert_eq!(l["observation"].as_array().unwrap().len(), 25);
        assert_eq!(l["achieved_goal"].as_array().unwrap().len(), 3);
        assert_eq!(l["desired_goal"], serde_json::json!([2.0, 0.8, 0.41]));
    }
    assert_eq!(lines[0]["reward"], 0.0);
    assert_eq!(lines[2]["reward"], -1.0);
}

#[test]
fn bad_scenarios_exit_with_code_2_and_say_why() {
    let cases = [
        ("not json", "invalid"),
        (
            r#"{"task":"fly","object_xy":null,"goal":[0,0,0],"actions":[]}"#,
            "unknown variant",
        ),
        (
            r#"{"task":"reach","object_xy":null,"goal":[0,0],"actions":[]}"#,
            "invalid",
        ),
        (
            r#"{"task":"reach","object_xy":[1,1],"goal":[1,1,1],"actions":[]}"#,
            "no object",
        ),
        (
            r#"{"task":"push","object_xy":[1,1],"goal":[1,1,1],"actions":[[1,2,3]]}"#,
            "invalid",
        ),
        (
            r#"{"task":"push","object_xy":[1,1],"goal":[1,1,1],"actions":[],"extra":1}"#,
            "unknown field",
        ),
    ];
    for (input, needle) in cases {
        let (code, out, err) = fetchrl(&["env", "replay", "-"], input);
        assert_eq!(code, 2, "{input}: {err}");
        assert!(out.is_empty(), "{input}: printed {out}");
        assert!(err.contains(needle), "{input}: {err}");
    }
    let (code, _, err) = fetchrl(&["env", "replay", "/nonexistent/scenario.json"], "");
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/scenario.json"), "{err}");
}

#[test]
fn missing_assets_name_the_fix() {
    let out = Command::new(env!("CARGO_BIN_EXE_fetchrl"))
        .args(["env", "info", "push"])
        .env("FETCHRL_ASSETS", "/nonexistent/assets")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("scripts/fetch-assets.sh") && err.contains("fetch/"),
        "{err}"
    );
}
