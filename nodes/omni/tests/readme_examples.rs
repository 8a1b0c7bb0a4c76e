//! The README's examples of what `omni` prints are what it prints: the config-error example is
//! reproduced from the shipped configs/robot.toml with the one value it names changed.

use std::path::Path;
use std::process::Command;

fn workspace() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// `configs/robot.toml:LINE: KEY: MESSAGE` as the README shows it.
fn readme_config_error() -> (usize, String, String) {
    let readme = std::fs::read_to_string(workspace().join("README.md")).expect("README.md");
    let start = readme.find("`configs/robot.toml:").expect("the README shows a config error");
    let example = &readme[start + 1..];
    let example = &example[..example.find('`').expect("a closing backtick")];
    let rest = example.strip_prefix("configs/robot.toml:").expect("the prefix");
    let (line, rest) = rest.split_once(": ").expect("line: key: message");
    let (key, message) = rest.split_once(": ").expect("key: message");
    (line.parse().expect("a line number"), key.to_owned(), message.to_owned())
}

#[test]
fn the_readme_config_error_is_what_omni_prints() {
    let (line, key, message) = readme_config_error();
    assert_eq!(key, "wheels.fr.port", "this test knows how to make the README's example");
    let shipped = std::fs::read_to_string(workspace().join("configs/robot.toml")).unwrap();
    // The fr wheel's port set to the value the README's message names, nothing else changed.
    let bad_value = message.split_whitespace().next().expect("the message names the value");
    let mut in_fr = false;
    let mut changed = false;
    let edited: Vec<String> = shipped
        .lines()
        .map(|l| {
            if l.starts_with('[') {
                in_fr = l.trim() == "[wheels.fr]";
            }
            if in_fr && !changed && l.starts_with("port = ") {
                changed = true;
                return format!("port = {bad_value}");
            }
            l.to_owned()
        })
        .collect();
    assert!(changed, "configs/robot.toml has no [wheels.fr] port");
    let dir = std::env::temp_dir().join(format!("omni-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.toml");
    std::fs::write(&file, edited.join("\n") + "\n").unwrap();

    let out = Command::new(env!("CARGO_BIN_EXE_omni"))
        .args(["simulate", "--robot-config"])
        .arg(&file)
        .output()
        .expect("runs omni");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let expected = format!("{}:{line}: {key}: {message}", file.display());
    assert!(stderr.contains(&expected), "README says\n  {expected}\nomni says\n  {stderr}");
    assert_eq!(out.status.code(), Some(2), "a config error exits 2: {stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
