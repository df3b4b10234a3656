fn main() {
    // The binary embeds CPython (for FMU plants through FMPy): run against the interpreter the
    // build linked, not another libpython on the library path.
    pyo3_build_config::add_libpython_rpath_link_args();
    // `sqlx::migrate!` embeds the migrations at compile time: a new one must rebuild the crate.
    println!("cargo:rerun-if-changed=migrations");
    println!("cargo:rerun-if-changed=build.rs");
}
