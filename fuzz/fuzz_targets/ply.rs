#![no_main]
//! Fuzz target `ply`: see [`lasesom_fuzz::check_ply`] for what it checks.

libfuzzer_sys::fuzz_target!(|data: &[u8]| lasesom_fuzz::check_ply(data));
