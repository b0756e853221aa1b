#![no_main]
//! Fuzz target `npz`: see [`lasesom_fuzz::check_npz`] for what it checks.

libfuzzer_sys::fuzz_target!(|data: &[u8]| lasesom_fuzz::check_npz(data));
