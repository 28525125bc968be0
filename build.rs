//! Embeds the git commit of the build, for the run_info record of every log.

use std::process::Command;

/// One line of `git` output, or `None` outside a repository.
fn git(args: &[&str]) -> Option<String> {
    let output = Command::new("git").args(args).output().ok()?;
    if !output.status.success() {
        return None;
    }
    let text = String::from_utf8(output.stdout).ok()?.trim().to_string();
    (!text.is_empty()).then_some(text)
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=PUSHGRASP_GIT_COMMIT={commit}");
    // Watch the files that change with the commit. In a worktree `.git` is a
    // file, so the paths come from git itself: a watched path that does not
    // exist would make cargo run this script (and relink) on every build.
    let (Some(git_dir), Some(common_dir)) = (
        git(&["rev-parse", "--git-dir"]),
        git(&["rev-parse", "--git-common-dir"]),
    ) else {
        return;
    };
    println!("cargo:rerun-if-changed={git_dir}/HEAD");
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        let loose = format!("{common_dir}/{branch}");
        if std::path::Path::new(&loose).exists() {
            println!("cargo:rerun-if-changed={loose}");
        }
    }
    let packed = format!("{common_dir}/packed-refs");
    if std::path::Path::new(&packed).exists() {
        println!("cargo:rerun-if-changed={packed}");
    }
}
