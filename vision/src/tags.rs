//! Tag bitmaps, taken from the AprilTag C library's own `apriltag_to_image`
//! (the code that draws apriltag-imgs), so a rendered tag is exactly the tag
//! the detector expects, in its orientation.

use crate::error::{Result, VisionError};

/// Cells across a tag36h11 image, white border included (10).
pub const TAG36H11_TOTAL_CELLS: usize = 10;
/// Cells across the black square, the tag's `size` (8).
pub const TAG36H11_BLACK_CELLS: usize = 8;

/// A tag image: `cells[row][col]`, row 0 at the top, `true` = white.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagBitmap {
    /// Tag id.
    pub id: u32,
    /// Cells across (total width).
    pub size: usize,
    /// Row-major cells, `size × size`, `true` is white.
    pub cells: Vec<bool>,
}

impl TagBitmap {
    /// White at (row, col), row 0 at the tag's top.
    #[inline]
    pub fn white(&self, row: usize, col: usize) -> bool {
        self.cells[row * self.size + col]
    }
}

/// The tag36h11 family's bitmaps.
pub fn tag36h11(id: u32) -> Result<TagBitmap> {
    // SAFETY: tag36h11_create returns an owned family that we destroy below;
    // apriltag_to_image returns an owned image_u8 that we destroy after copying.
    unsafe {
        let fam = apriltag_sys::tag36h11_create();
        if fam.is_null() {
            return Err(VisionError::Other("apriltag: tag36h11_create failed".into()));
        }
        let count = (*fam).ncodes;
        if id >= count {
            apriltag_sys::tag36h11_destroy(fam);
            return Err(VisionError::BadTagId { id, family: "tag36h11", count });
        }
        let im = apriltag_sys::apriltag_to_image(fam, id as i32);
        let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
        let buf = std::slice::from_raw_parts((*im).buf, stride * h);
        let mut cells = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                cells.push(buf[r * stride + c] > 127);
            }
        }
        apriltag_sys::image_u8_destroy(im);
        apriltag_sys::tag36h11_destroy(fam);
        Ok(TagBitmap { id, size: w, cells })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tag36h11_has_a_black_square_inside_a_white_border() {
        let t = tag36h11(0).unwrap();
        assert_eq!(t.size, TAG36H11_TOTAL_CELLS);
        for i in 0..10 {
            assert!(t.white(0, i) && t.white(9, i) && t.white(i, 0) && t.white(i, 9), "white outer ring");
        }
        for i in 1..9 {
            assert!(!t.white(1, i) && !t.white(8, i) && !t.white(i, 1) && !t.white(i, 8), "black border ring");
        }
        assert_ne!(tag36h11(0).unwrap(), tag36h11(1).unwrap());
        assert!(matches!(tag36h11(5000), Err(VisionError::BadTagId { .. })));
    }
}
