//! Links the backend worker against the Python it was built with.
//!
//! pyo3 links `libpython3.x.so` by name; without an rpath the loader may find another copy
//! (Debian's 3.11.2 next to pyenv's 3.11.7) and the worker would run a different interpreter
//! than the venv's packages were built for. The rpath points at `$PYO3_PYTHON`'s LIBDIR.

use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    let python = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .args(["-c", "import sysconfig; print(sysconfig.get_config_var('LIBDIR') or '')"])
        .output()
        .unwrap_or_else(|e| panic!("build.rs: cannot run {python} (set PYO3_PYTHON to the Python 3.11 to embed): {e}"));
    let libdir = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if !libdir.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libdir}");
    }
}
