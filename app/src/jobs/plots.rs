//! PNG charts for the results (grouped bars with axes, ticks, labels and a legend), drawn with
//! the `image` crate and text rasterized by `ab_glyph` from the Ubuntu font egui ships.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use image::{Rgb, RgbImage};
use std::path::Path;

const PALETTE: [[u8; 3]; 6] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]];

fn font() -> FontRef<'static> {
    FontRef::try_from_slice(epaint_default_fonts::UBUNTU_LIGHT).expect("egui's bundled Ubuntu font parses")
}

/// Width of `text` at `size` px.
fn text_width(f: &FontRef, size: f32, text: &str) -> f32 {
    let s = f.as_scaled(PxScale::from(size));
    text.chars().map(|c| s.h_advance(f.glyph_id(c))).sum()
}

/// Draws `text` with its baseline at y, starting at x (alpha-blended coverage).
fn draw_text(img: &mut RgbImage, f: &FontRef, size: f32, x: f32, y: f32, text: &str, color: [u8; 3]) {
    let scale = PxScale::from(size);
    let s = f.as_scaled(scale);
    let mut pen = x;
    for c in text.chars() {
        let id = f.glyph_id(c);
        let g = id.with_scale_and_position(scale, ab_glyph::point(pen, y));
        pen += s.h_advance(id);
        let Some(o) = f.outline_glyph(g) else { continue };
        let b = o.px_bounds();
        o.draw(|gx, gy, cov| {
            let (px, py) = (b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                let p = img.get_pixel_mut(px as u32, py as u32);
                for k in 0..3 {
                    p.0[k] = (p.0[k] as f32 * (1.0 - cov) + color[k] as f32 * cov).round() as u8;
                }
            }
        });
    }
}

fn fill(img: &mut RgbImage, x0: i32, y0: i32, x1: i32, y1: i32, color: [u8; 3]) {
    for y in y0.min(y1).max(0)..y0.max(y1).min(img.height() as i32) {
        for x in x0.min(x1).max(0)..x0.max(x1).min(img.width() as i32) {
            img.put_pixel(x as u32, y as u32, Rgb(color));
        }
    }
}

/// A grouped bar chart: one group per `groups` entry, one bar per series in each group.
/// Values may be negative; `ymax` fixes the top of the axis (e.g. 1 for rates).
pub fn bar_chart(path: &Path, title: &str, groups: &[String], series: &[(String, Vec<f64>)], ymax: Option<f64>) -> anyhow::Result<()> {
    let (w, h) = (900u32, 480u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let f = font();
    let (left, right, top, bottom) = (70.0f32, 150.0f32, 50.0f32, 60.0f32);
    let (pw, ph) = (w as f32 - left - right, h as f32 - top - bottom);
    let vals = series.iter().flat_map(|s| s.1.iter().copied()).filter(|v| v.is_finite());
    let (mut lo, mut hi) = vals.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    if let Some(m) = ymax {
        hi = hi.max(m);
    }
    if hi - lo < 1e-9 {
        hi = lo + 1.0;
    }
    // Round the axis to a tick step of 1, 2 or 5 × 10^k.
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    lo = (lo / step).floor() * step;
    hi = (hi / step).ceil() * step;
    let y_of = |v: f64| top + ph * (1.0 - ((v - lo) / (hi - lo)) as f32);
    draw_text(&mut img, &f, 20.0, left, 30.0, title, [20, 20, 20]);
    let mut t = lo;
    while t <= hi + step * 0.01 {
        let y = y_of(t);
        fill(&mut img, left as i32, y as i32, (left + pw) as i32, y as i32 + 1, [225, 225, 225]);
        let label = if step >= 1.0 { format!("{t:.0}") } else { format!("{t:.*}", (-step.log10().floor()) as usize) };
        draw_text(&mut img, &f, 14.0, left - 8.0 - text_width(&f, 14.0, &label), y + 5.0, &label, [60, 60, 60]);
        t += step;
    }
    fill(&mut img, left as i32, top as i32, left as i32 + 1, (top + ph) as i32, [40, 40, 40]);
    fill(&mut img, left as i32, y_of(0.0) as i32, (left + pw) as i32, y_of(0.0) as i32 + 1, [40, 40, 40]);
    let gw = pw / groups.len().max(1) as f32;
    let bw = gw * 0.8 / series.len().max(1) as f32;
    for (gi, g) in groups.iter().enumerate() {
        let gx = left + gi as f32 * gw + gw * 0.1;
        for (si, (_, v)) in series.iter().enumerate() {
            let Some(&val) = v.get(gi).filter(|x| x.is_finite()) else { continue };
            let x0 = gx + si as f32 * bw;
            fill(&mut img, x0 as i32 + 1, y_of(0.0) as i32, (x0 + bw) as i32 - 1, y_of(val) as i32, PALETTE[si % PALETTE.len()]);
        }
        draw_text(&mut img, &f, 15.0, left + gi as f32 * gw + (gw - text_width(&f, 15.0, g)) / 2.0, top + ph + 25.0, g, [30, 30, 30]);
    }
    for (si, (name, _)) in series.iter().enumerate() {
        let y = top + 10.0 + si as f32 * 24.0;
        fill(&mut img, (left + pw + 20.0) as i32, y as i32, (left + pw + 36.0) as i32, y as i32 + 16, PALETTE[si % PALETTE.len()]);
        draw_text(&mut img, &f, 15.0, left + pw + 44.0, y + 13.0, name, [30, 30, 30]);
    }
    img.save(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_chart_draws_each_bar_in_its_series_colour_to_its_height() {
        let p = std::env::temp_dir().join(format!("dexdiff-chart-{}.png", std::process::id()));
        let groups = vec!["basic".to_string(), "empty".to_string()];
        bar_chart(&p, "success rate", &groups, &[("gcad".into(), vec![1.0, 0.5]), ("bc".into(), vec![0.25, 0.0])], Some(1.0)).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        let (blue, orange) = (count(PALETTE[0]), count(PALETTE[1]));
        // gcad's bars sum to 1.5, bc's to 0.25 (+ one legend swatch each): about 6 : 1.
        assert!(blue > 4 * orange && orange > 0, "blue {blue} orange {orange}");
        // Text was drawn (dark anti-aliased pixels beyond the axes).
        assert!(img.pixels().filter(|p| p.0[0] < 100 && p.0[1] < 100 && p.0[2] < 100).count() > 200);
        let _ = std::fs::remove_file(&p);
    }
}
