//! A wall-clock stamp drawn into camera frames, for measuring the remote attendee's
//! glass-to-glass latency: the camera draws the time it handed a frame on (milliseconds, low 32
//! bits), the browser reads it back from the picture it shows and subtracts it from the time it
//! shows it (`avatar bench remote`; both ends share the machine's clock on loopback).
//!
//! The layout survives H.264: 32 bits as 16x16 blocks (one macroblock each), most significant
//! first, in two rows of 16 from the top-left corner; white is 1, black is 0. The page's reader
//! (`tests/browser/latency.py`) samples each block's centre.

/// Side of a bit's block, pixels.
pub const BLOCK: usize = 16;
/// Bits a row holds.
pub const PER_ROW: usize = 16;

/// Draws `ms` into a BGR frame of `width` x `height`; a frame too small for the stamp is left
/// as it is.
pub fn draw(bgr: &mut [u8], width: usize, height: usize, ms: u32) {
    if width < BLOCK * PER_ROW || height < 2 * BLOCK || bgr.len() < width * height * 3 {
        return;
    }
    for bit in 0..32 {
        let on = (ms >> (31 - bit)) & 1 == 1;
        let (bx, by) = ((bit % PER_ROW) * BLOCK, (bit / PER_ROW) * BLOCK);
        for y in by..by + BLOCK {
            let row = &mut bgr[(y * width + bx) * 3..(y * width + bx + BLOCK) * 3];
            row.fill(if on { 255 } else { 0 });
        }
    }
}

/// The wall clock's milliseconds, low 32 bits: what [`draw`] stamps.
pub fn now_ms() -> u32 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_go_most_significant_first_in_two_rows_of_macroblocks() {
        let (w, h) = (320, 240);
        let mut bgr = vec![128u8; w * h * 3];
        // 0b1000...0001 0100...0000: bit 0 (top-left), bit 15 (end of row 1), bit 17.
        let ms = (1 << 31) | (1 << 16) | (1 << 14);
        draw(&mut bgr, w, h, ms);
        let at = |x: usize, y: usize| bgr[(y * w + x) * 3];
        let centre = |bit: usize| at((bit % 16) * 16 + 8, (bit / 16) * 16 + 8);
        let on: Vec<usize> = (0..32).filter(|&b| centre(b) == 255).collect();
        assert_eq!(on, vec![0, 15, 17]);
        assert!((0..32).all(|b| matches!(centre(b), 0 | 255)));
        // Nothing outside the stamp is touched.
        assert_eq!(at(256, 0), 128);
        assert_eq!(at(0, 32), 128);
    }

    #[test]
    fn a_frame_too_small_is_left_alone() {
        let mut bgr = vec![7u8; 100 * 20 * 3];
        draw(&mut bgr, 100, 20, u32::MAX);
        assert!(bgr.iter().all(|&b| b == 7));
    }
}
