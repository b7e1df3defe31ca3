//! Images: PNG and raw RGB8 conversions of camera frames.

/// Bytes of a raw RGB8 frame (saturating; a saturated value never matches a real length).
pub(super) fn raw_rgb8_len(width: u32, height: u32) -> u64 {
    u64::from(width)
        .saturating_mul(u64::from(height))
        .saturating_mul(3)
}

/// Raw RGB8 → PNG (lossless). The caller has validated the size.
pub(crate) fn raw_rgb8_to_png(width: u32, height: u32, data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    writer
        .write_image_data(data)
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    writer
        .finish()
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    Ok(out)
}

/// PNG written by [`raw_rgb8_to_png`] → the raw RGB8 bytes, checking the size.
pub(crate) fn png_to_raw_rgb8(
    width: u32,
    height: u32,
    png_bytes: &[u8],
) -> Result<Vec<u8>, String> {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("PNG decoding failed: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "PNG too large to decode".to_owned())?;
    let expected = raw_rgb8_len(width, height);
    // A raw frame travelled inside one wire message, so it is smaller than that; a bigger claim
    // comes from a damaged file and must not become a huge allocation.
    if expected > corral_wire::MAX_MESSAGE_BYTES as u64 || size as u64 != expected {
        return Err(format!(
            "PNG decodes to {size} bytes, expected {width}x{height} RGB8 ({expected} bytes)"
        ));
    }
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("PNG decoding failed: {e}"))?;
    if info.width != width
        || info.height != height
        || info.color_type != png::ColorType::Rgb
        || info.bit_depth != png::BitDepth::Eight
    {
        return Err(format!(
            "PNG is {}x{} {:?}/{:?}, expected {width}x{height} RGB8",
            info.width, info.height, info.color_type, info.bit_depth
        ));
    }
    buf.truncate(info.buffer_size());
    Ok(buf)
}
