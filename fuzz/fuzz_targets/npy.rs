#![no_main]
//! Fuzz target `npy`: see [`lasesom_fuzz::check_npy`] for what it checks.

libfuzzer_sys::fuzz_target!(|data: &[u8]| lasesom_fuzz::check_npy(data));
