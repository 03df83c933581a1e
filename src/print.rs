//! `pendulum rig print`: a rig's tags and a calibration board at true scale,
//! as PDF (through the `pdf-writer` crate) or SVG.
//!
//! A sheet is a list of pages of drawing operations in millimetres, origin
//! at the page's top left, y down. Both writers draw the same operations:
//! PDF in points (72 to the inch, y up), SVG in millimetres.

use anyhow::{bail, Result};
use pendulum_calib::camera::Board;
use pendulum_vision::rig::Rig;
use pendulum_vision::tags::{tag36h11, TAG36H11_BLACK_CELLS, TAG36H11_TOTAL_CELLS};

/// One drawing operation, mm.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// A filled rectangle, its top-left corner, width and height; grey 0 is black.
    Rect { x: f64, y: f64, w: f64, h: f64, grey: f64 },
    /// A straight line, its width in mm; dashed for fold marks.
    Line { x1: f64, y1: f64, x2: f64, y2: f64, width: f64, dashed: bool },
    /// A line of ASCII text, its baseline's left end, its size in points.
    Text { x: f64, y: f64, size_pt: f64, text: String },
}

/// A paper size, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paper {
    pub width: f64,
    pub height: f64,
}

impl Paper {
    /// `a4` or `letter`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "a4" => Ok(Paper { width: 210.0, height: 297.0 }),
            "letter" => Ok(Paper { width: 215.9, height: 279.4 }),
            _ => bail!("--paper takes a4 or letter, got `{s}`"),
        }
    }
}

/// The page margin, mm: what most printers can reach.
const MARGIN: f64 = 12.0;

/// Pages of operations, laid out top to bottom.
pub struct Sheet {
    pub paper: Paper,
    pub pages: Vec<Vec<Op>>,
    y: f64,
}

impl Sheet {
    fn new(paper: Paper) -> Self {
        Sheet { paper, pages: vec![Vec::new()], y: MARGIN }
    }

    /// Room for a block `h` mm tall: a new page when this one is full.
    /// Returns the block's top.
    fn block(&mut self, h: f64) -> Result<f64> {
        if h > self.paper.height - 2.0 * MARGIN {
            bail!("a block {h:.1} mm tall does not fit on a {:.0} mm page within its {MARGIN} mm margins", self.paper.height);
        }
        if self.y + h > self.paper.height - MARGIN {
            self.pages.push(Vec::new());
            self.y = MARGIN;
        }
        let top = self.y;
        self.y += h;
        Ok(top)
    }

    fn op(&mut self, op: Op) {
        if let Some(p) = self.pages.last_mut() {
            p.push(op);
        }
    }

    fn text(&mut self, x: f64, y: f64, size_pt: f64, text: impl Into<String>) {
        self.op(Op::Text { x, y, size_pt, text: text.into() });
    }

    fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, dashed: bool) {
        self.op(Op::Line { x1, y1, x2, y2, width: 0.2, dashed });
    }

    /// A tag36h11 tag whose black square, `size_mm` wide, has its top-left
    /// corner at (x, y): its black cells (the white ones, and the one-cell
    /// white border, are the paper).
    fn tag(&mut self, id: u32, x: f64, y: f64, size_mm: f64) -> Result<()> {
        let bitmap = tag36h11(id)?;
        let cell = size_mm / TAG36H11_BLACK_CELLS as f64;
        let border = (TAG36H11_TOTAL_CELLS - TAG36H11_BLACK_CELLS) as f64 / 2.0;
        for row in 0..bitmap.size {
            // runs of black cells along the row, one rectangle each
            let mut col = 0;
            while col < bitmap.size {
                if bitmap.white(row, col) {
                    col += 1;
                    continue;
                }
                let start = col;
                while col < bitmap.size && !bitmap.white(row, col) {
                    col += 1;
                }
                self.op(Op::Rect { x: x + (start as f64 - border) * cell, y: y + (row as f64 - border) * cell, w: (col - start) as f64 * cell, h: cell, grey: 0.0 });
            }
        }
        Ok(())
    }
}

fn mm(m: f64) -> f64 {
    m * 1e3
}

/// The sheet for a rig: a header, a 100 mm scale bar, each rod tag on a
/// patch of the rod's face with cut and fold marks, each cart tag; and the
/// calibration board when `board` is given.
pub fn rig_sheet(rig: &Rig, rig_name: &str, board: Option<(&Board, &str)>, paper: Paper) -> Result<Sheet> {
    let mut s = Sheet::new(paper);
    let left = MARGIN;
    let top = s.block(16.0)?;
    s.text(left, top + 5.0, 12.0, format!("pendulum rig print: {rig_name}"));
    s.text(left, top + 10.5, 9.0, "Print at 100 % (actual size: no fit to page). The bar below must measure 100 mm; if not, the tags are the wrong size.");
    s.text(left, top + 15.0, 9.0, "Each tag's black square is the size printed beside it; keep its white border (one cell all round) uncovered.");
    // the scale bar: 100 mm, a tick every 10 mm
    let top = s.block(14.0)?;
    let y = top + 4.0;
    s.op(Op::Rect { x: left, y, w: 100.0, h: 2.0, grey: 0.0 });
    for k in 0..=10 {
        let x = left + 10.0 * k as f64;
        s.line(x, y - 2.0, x, y + 4.0, false);
        s.text(x - 1.5, y + 8.0, 7.0, format!("{}", 10 * k));
    }
    s.text(left + 104.0, y + 2.5, 9.0, "100 mm");
    // rod tags, each on a patch of the rod's face
    let (face, side) = (mm(rig.pendulum.rod_width), mm(rig.pendulum.rod_thickness));
    for t in &rig.tags {
        let size = mm(t.size);
        let cell = size / TAG36H11_BLACK_CELLS as f64;
        let patch_h = size + 2.0 * cell + 4.0;
        let top = s.block(patch_h + 14.0)?;
        let cx = left + side + face / 2.0 + 4.0;
        let (y0, y1) = (top + 6.0, top + 6.0 + patch_h);
        s.tag(t.id, cx - size / 2.0, y0 + 2.0 + cell, size)?;
        // cut along the sides' outer edges, fold along the face's edges:
        // marks above and below the patch, clear of the tag
        for (x, dashed) in [(cx - face / 2.0 - side, false), (cx + face / 2.0 + side, false), (cx - face / 2.0, true), (cx + face / 2.0, true)] {
            s.line(x, y0 - 5.0, x, y0 - 1.0, dashed);
            s.line(x, y1 + 1.0, x, y1 + 5.0, dashed);
        }
        for y in [y0, y1] {
            s.line(cx - face / 2.0 - side - 5.0, y, cx - face / 2.0 - side - 1.0, y, false);
            s.line(cx + face / 2.0 + side + 1.0, y, cx + face / 2.0 + side + 5.0, y, false);
        }
        let tx = cx + face / 2.0 + side + 8.0;
        s.text(tx, y0 + 4.0, 10.0, format!("rod tag {} (tag36h11): black square {:.1} mm", t.id, size));
        s.text(tx, y0 + 9.0, 8.0, format!("centre at s = {:.1} mm from the pivot; top edge toward the rod's tip", mm(t.s)));
        s.text(tx, y0 + 13.5, 8.0, format!("cut on the solid marks, fold on the dashed (face {:.1} mm, sides {:.1} mm)", face, side));
    }
    for t in &rig.cart_tags {
        let size = mm(t.size);
        let cell = size / TAG36H11_BLACK_CELLS as f64;
        let top = s.block(size + 2.0 * cell + 12.0)?;
        let (x0, y0) = (left + cell + 4.0, top + 4.0 + cell);
        s.tag(t.id, x0, y0, size)?;
        // corner marks one cell outside the black square: the white border's edge
        let (a, b) = (x0 - cell, x0 + size + cell);
        let (c, d) = (y0 - cell, y0 + size + cell);
        for (x, y, dx, dy) in [(a, c, -1.0, -1.0), (b, c, 1.0, -1.0), (a, d, -1.0, 1.0), (b, d, 1.0, 1.0)] {
            s.line(x + dx, y, x + 4.0 * dx, y, false);
            s.line(x, y + dy, x, y + 4.0 * dy, false);
        }
        let tx = b + 8.0;
        s.text(tx, y0 + 4.0, 10.0, format!("cart tag {} (tag36h11): black square {:.1} mm", t.id, size));
        s.text(tx, y0 + 9.0, 8.0, format!("upright on the cart's front face, its centre at dx {:.1} mm, dz {:.1} mm", mm(t.dx), mm(t.dz)));
    }
    if let Some((board, spec)) = board {
        board_page(&mut s, board, spec)?;
    }
    Ok(s)
}

/// The calibration board on a page of its own, with its parameters.
fn board_page(s: &mut Sheet, board: &Board, spec: &str) -> Result<()> {
    // below its 16 mm header, with the block's 2 mm
    let (w_avail, h_avail) = (s.paper.width - 2.0 * MARGIN, s.paper.height - 2.0 * MARGIN - 18.0);
    s.pages.push(Vec::new());
    s.y = MARGIN;
    let left = MARGIN;
    let top = s.block(16.0)?;
    let (w, h, what) = match *board {
        Board::Chess { cols, rows, square_m } => (
            (cols + 1) as f64 * mm(square_m),
            (rows + 1) as f64 * mm(square_m),
            format!("{cols} x {rows} inner corners, {:.1} mm squares; the black corner square is the top left (the first inner corner is beside it)", mm(square_m)),
        ),
        Board::AprilGrid { cols, rows, tag_m, gap_m } => {
            let pitch = mm(tag_m + gap_m);
            (cols as f64 * pitch - mm(gap_m), rows as f64 * pitch - mm(gap_m), format!("{cols} x {rows} tag36h11 tags, ids 0.. row by row, black squares {:.1} mm, {:.1} mm apart", mm(tag_m), mm(gap_m)))
        }
        Board::Charuco { .. } => bail!("rig print --board draws chess and aprilgrid boards; for a ChArUco board use OpenCV's own drawing (cv::aruco::CharucoBoard::draw)"),
    };
    if w > w_avail || h > h_avail {
        bail!("the board {spec} is {w:.0} x {h:.0} mm; a {:.0} x {:.0} mm page holds {w_avail:.0} x {h_avail:.0} within its margins: use smaller squares or fewer", s.paper.width, s.paper.height);
    }
    s.text(left, top + 5.0, 12.0, format!("calibration board {spec}"));
    s.text(left, top + 10.5, 8.0, what);
    s.text(left, top + 15.0, 8.0, "Print at 100 %, check a square with a ruler, and glue it flat on something rigid.");
    let top = s.block(h + 2.0)?;
    let (x0, y0) = (left + (w_avail - w) / 2.0, top + 1.0);
    match *board {
        Board::Chess { cols, rows, square_m } => {
            let sq = mm(square_m);
            for j in 0..=rows {
                for i in 0..=cols {
                    if (i + j) % 2 == 0 {
                        s.op(Op::Rect { x: x0 + i as f64 * sq, y: y0 + j as f64 * sq, w: sq, h: sq, grey: 0.0 });
                    }
                }
            }
        }
        Board::AprilGrid { cols, rows, tag_m, gap_m } => {
            let pitch = mm(tag_m + gap_m);
            for r in 0..rows {
                for c in 0..cols {
                    s.tag((r * cols + c) as u32, x0 + c as f64 * pitch, y0 + r as f64 * pitch, mm(tag_m))?;
                }
            }
        }
        Board::Charuco { .. } => {}
    }
    Ok(())
}

/// PostScript points per millimetre.
const PT_PER_MM: f64 = 72.0 / 25.4;

/// The sheet as a PDF, one page per page, text in Helvetica.
pub fn to_pdf(sheet: &Sheet) -> Vec<u8> {
    use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, Str};
    let mut pdf = Pdf::new();
    let (catalog, tree, font) = (Ref::new(1), Ref::new(2), Ref::new(3));
    let font_name = Name(b"F1");
    let n = sheet.pages.len() as i32;
    let page_ref = |k: i32| Ref::new(4 + 2 * k);
    let content_ref = |k: i32| Ref::new(5 + 2 * k);
    pdf.catalog(catalog).pages(tree);
    pdf.pages(tree).kids((0..n).map(page_ref)).count(n);
    pdf.type1_font(font).base_font(Name(b"Helvetica"));
    let (pw, ph) = (sheet.paper.width * PT_PER_MM, sheet.paper.height * PT_PER_MM);
    for (k, ops) in sheet.pages.iter().enumerate() {
        let k = k as i32;
        let mut page = pdf.page(page_ref(k));
        page.media_box(Rect::new(0.0, 0.0, pw as f32, ph as f32));
        page.parent(tree);
        page.contents(content_ref(k));
        page.resources().fonts().pair(font_name, font);
        page.finish();
        let mut c = Content::new();
        // y down in mm → y up in points
        let px = |x: f64| (x * PT_PER_MM) as f32;
        let py = |y: f64| (ph - y * PT_PER_MM) as f32;
        for op in ops {
            match op {
                Op::Rect { x, y, w, h, grey } => {
                    c.set_fill_gray(*grey as f32);
                    c.rect(px(*x), py(y + h), (w * PT_PER_MM) as f32, (h * PT_PER_MM) as f32);
                    c.fill_nonzero();
                }
                Op::Line { x1, y1, x2, y2, width, dashed } => {
                    c.set_line_width((width * PT_PER_MM) as f32);
                    c.set_stroke_gray(0.0);
                    if *dashed {
                        c.set_dash_pattern([3.0, 2.0], 0.0);
                    } else {
                        c.set_dash_pattern([], 0.0);
                    }
                    c.move_to(px(*x1), py(*y1));
                    c.line_to(px(*x2), py(*y2));
                    c.stroke();
                }
                Op::Text { x, y, size_pt, text } => {
                    c.set_fill_gray(0.0);
                    c.begin_text();
                    c.set_font(font_name, *size_pt as f32);
                    c.next_line(px(*x), py(*y));
                    let ascii: String = text.chars().map(|ch| if ch.is_ascii() { ch } else { '?' }).collect();
                    c.show(Str(ascii.as_bytes()));
                    c.end_text();
                }
            }
        }
        pdf.stream(content_ref(k), &c.finish());
    }
    pdf.finish()
}

/// The sheet as one SVG in millimetres, its pages one below the other
/// (10 mm apart, each outlined in light grey).
pub fn to_svg(sheet: &Sheet) -> String {
    let (w, h) = (sheet.paper.width, sheet.paper.height);
    let gap = 10.0;
    let total = sheet.pages.len() as f64 * (h + gap) - gap;
    let mut out = format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}mm\" height=\"{total}mm\" viewBox=\"0 0 {w} {total}\">\n");
    for (k, ops) in sheet.pages.iter().enumerate() {
        let dy = k as f64 * (h + gap);
        out += &format!("<g transform=\"translate(0 {dy})\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\" stroke=\"#ccc\" stroke-width=\"0.2\"/>\n");
        for op in ops {
            match op {
                Op::Rect { x, y, w, h, grey } => {
                    let g = (grey * 255.0).round() as u8;
                    out += &format!("<rect x=\"{x:.4}\" y=\"{y:.4}\" width=\"{w:.4}\" height=\"{h:.4}\" fill=\"rgb({g},{g},{g})\"/>\n");
                }
                Op::Line { x1, y1, x2, y2, width, dashed } => {
                    let dash = if *dashed { " stroke-dasharray=\"1.06 0.71\"" } else { "" };
                    out += &format!("<line x1=\"{x1:.4}\" y1=\"{y1:.4}\" x2=\"{x2:.4}\" y2=\"{y2:.4}\" stroke=\"black\" stroke-width=\"{width}\"{dash}/>\n");
                }
                Op::Text { x, y, size_pt, text } => {
                    let escaped = text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
                    out += &format!("<text x=\"{x:.4}\" y=\"{y:.4}\" font-family=\"Helvetica, Arial, sans-serif\" font-size=\"{:.3}\">{escaped}</text>\n", size_pt / PT_PER_MM);
                }
            }
        }
        out += "</g>\n";
    }
    out += "</svg>\n";
    out
}
