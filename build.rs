//! Records the git revision the program is built from (when built from a checkout), for
//! summary.json: a result found later says which code made it.

fn main() {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let revision = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(rev) if git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty()) => {
            format!("{rev}+modified")
        }
        Some(rev) => rev,
        None => String::new(),
    };
    println!("cargo:rustc-env=PERIMPACT_GIT_REVISION={revision}");
    // A new commit moves a branch head; a checkout moves HEAD.
    for path in [".git/HEAD", ".git/refs/heads", ".git/packed-refs", ".git/index"] {
        println!("cargo:rerun-if-changed={path}");
    }
}
