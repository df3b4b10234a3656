fn main() {
    // Run against the interpreter the build linked (not another libpython on the library path).
    pyo3_build_config::add_libpython_rpath_link_args();
}
