//! Fuzz target: the dataset image decoder (`bhu_scene::nuscenes::sequence::decode_rgb`, zune-jpeg
//! for JPEG, the `image` crate otherwise) must never panic, and what it returns must be a
//! consistent RGB8 buffer.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((rgb, w, h)) = bhu_scene::nuscenes::sequence::decode_rgb(data) {
        assert_eq!(rgb.len(), w as usize * h as usize * 3);
    }
});
