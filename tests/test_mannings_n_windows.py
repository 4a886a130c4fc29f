"""The Manning n raster of a long thin grid, written window by window, is the code -> n map cell by cell."""

from __future__ import annotations

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin

from hydrorisk_gis.ops import mannings_n as mn


def _operating(path, codes):
    with rasterio.open(path, "w", driver="GTiff", width=codes.shape[1], height=codes.shape[0], count=2,
                       dtype="float32", crs=CRS.from_epsg(26917), transform=from_origin(500000, 3000000, 0.25, 0.25),
                       nodata=np.nan, tiled=True, blockxsize=256, blockysize=256) as dst:
        dst.write(np.stack([np.where(np.isfinite(codes), 95.0, np.nan), codes]).astype(np.float32))
        dst.set_band_description(1, "speed_kmh")
        dst.set_band_description(2, "surface_code")


def test_windows_of_a_wide_grid_equal_the_cell_by_cell_map(tmp_path, monkeypatch):
    rng = np.random.default_rng(5)
    codes = rng.choice([1.0, 2.0, np.nan], size=(40, 3000), p=[0.45, 0.35, 0.2])
    _operating(tmp_path / "operating.tif", codes)
    table, off = {1: 0.013, 2: 0.016}, 0.03
    want = np.where(codes == 1, 0.013, np.where(codes == 2, 0.016, off)).astype(np.float32)
    hashes = set()
    for cells in (1 << 22, 40 * 512, 4096):  # one window; windows of 512 columns; of 256 (the floor)
        monkeypatch.setattr(mn, "WINDOW_CELLS", cells)
        out = tmp_path / f"n_{cells}.tif"
        res = mn.write_mannings_n_raster(tmp_path / "operating.tif", out, mannings_n_by_code=table,
                                         off_lane_mannings_n=off, block_rows=16)
        with rasterio.open(out) as src:
            assert np.array_equal(src.read(1), want)
        assert res["cells"] == {"1": int((codes == 1).sum()), "2": int((codes == 2).sum()),
                                "off_lane": int(np.isnan(codes).sum())}
        hashes.add(out.read_bytes())
    assert len(hashes) == 1  # the file does not follow the windows
