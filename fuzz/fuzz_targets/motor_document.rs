#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    motor_phm_fuzz::motor_document(data);
});
