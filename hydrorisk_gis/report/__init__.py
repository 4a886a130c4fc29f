"""The report of a run: figures, tables and the interactive map (``hydrorisk figures``).

Sits at the ops layer: it reads the stage files and the risk GeoPackage through
``io`` and draws with matplotlib and folium; it imports kernels, io and ops, never
commands.  Modules, one per figure family:

- :mod:`~hydrorisk_gis.report.build` — :func:`~hydrorisk_gis.report.build.build_report`, the whole report;
- :mod:`~hydrorisk_gis.report.params` — the parameters the run used, read from its outputs;
- :mod:`~hydrorisk_gis.report.units` — SI or US customary labels and conversions;
- :mod:`~hydrorisk_gis.report.grids` — pooled, windowed and streamed raster reads;
- :mod:`~hydrorisk_gis.report.envelopes` — H_P vs PM (seed Fig. 2), PE and PM (Fig. 5);
- :mod:`~hydrorisk_gis.report.maps` — WFT with flow vectors (Fig. 4), the risk map;
- :mod:`~hydrorisk_gis.report.split` — H_R split by mechanism and WFT class;
- :mod:`~hydrorisk_gis.report.hotspots` — the ranked hotspot table;
- :mod:`~hydrorisk_gis.report.html_map` — the interactive HTML map (``map.html``).
"""
