#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    motor_phm_fuzz::cycle_json(data);
});
