//! Saving an episode for people: an animated GIF or numbered PNG frames.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbImage, RgbaImage};

use crate::error::{Error, Result};

/// The game runs at 30 frames per second; a GIF's delays are in whole hundredths of a second,
/// so frames are shown for 3/100 s (33 fps, the closest GIFs can do).
const GIF_DELAY_MS: u32 = 30;

/// Writes `frames` as a looping animated GIF.
pub fn save_gif(frames: &[RgbImage], path: &Path) -> Result<()> {
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = GifEncoder::new_with_speed(BufWriter::new(file), 30);
    enc.set_repeat(Repeat::Infinite)
        .map_err(|e| Error::image(path, e))?;
    let delay = Delay::from_numer_denom_ms(GIF_DELAY_MS, 1);
    for f in frames {
        let rgba: RgbaImage = image::DynamicImage::ImageRgb8(f.clone()).into_rgba8();
        enc.encode_frame(Frame::from_parts(rgba, 0, 0, delay))
            .map_err(|e| Error::image(path, e))?;
    }
    Ok(())
}

/// Writes `frames` as `dir/frame_00000.png`, `frame_00001.png`, ... into `dir`, new or empty.
pub fn save_png_frames(frames: &[RgbImage], dir: &Path) -> Result<()> {
    check_output(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    for (i, f) in frames.iter().enumerate() {
        let path = dir.join(format!("frame_{i:05}.png"));
        f.save(&path).map_err(|e| Error::image(&path, e))?;
    }
    Ok(())
}

/// Saves as a GIF when `path` ends in `.gif`, otherwise as a folder of PNG frames (a new or
/// empty folder: see [`check_output`]).
pub fn save_episode(frames: &[RgbImage], path: &Path) -> Result<()> {
    if is_gif(path) {
        save_gif(frames, path)
    } else {
        save_png_frames(frames, path)
    }
}

fn is_gif(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gif"))
}

/// Refuses, before an episode is played, an output that [`save_episode`] would refuse: a folder
/// of frames that already holds something (the frames would land among its files, and overwrite
/// an earlier episode's), or a path that is a folder where a GIF is asked for.
pub fn check_output(path: &Path) -> Result<()> {
    if is_gif(path) {
        if path.is_dir() {
            return Err(Error::invalid(format!(
                "{} is a folder, not a GIF file to write",
                path.display()
            )));
        }
        return Ok(());
    }
    if path.exists() && !(path.is_dir() && crate::checkpoint::is_empty_dir(path)?) {
        return Err(Error::invalid(format!(
            "{} already exists and is not an empty folder: PNG frames go into a new or empty \
             folder (a path ending in .gif writes one GIF file)",
            path.display()
        )));
    }
    Ok(())
}
