//! Fixed-size zero-copy samples and service names of the slosh loop.
