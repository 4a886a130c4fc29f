"""A QGIS project (.qgs XML, zipped as .qgz) stored inside the GeoPackage.

QGIS 3.22 keeps projects in a GeoPackage in the table
``qgis_projects(name TEXT PRIMARY KEY, metadata BLOB, content BLOB)``, where
``content`` is the *hex text* of the zipped project (.qgz) and ``metadata`` is a
small JSON object with ``last_modified_time`` and ``last_modified_user`` (this is
what ``QgsGeoPackageProjectStorage`` writes and reads back with
``QByteArray::fromHex``; checked against QGIS 3.22.16 by writing a project with
``QgsProject.write("geopackage:…?projectName=…")`` and by the real-client test).
Project ▸ Open From ▸ GeoPackage lists it.

Layer sources are written relative to the GeoPackage (``./risk.gpkg|layername=…``,
``GPKG:./risk.gpkg:<raster table>``): QGIS resolves them against the folder of the
GeoPackage that holds the project, so the file can be copied anywhere (under the
same file name).
"""

from __future__ import annotations

import getpass
import io
import sqlite3
import uuid
import zipfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from xml.etree import ElementTree as ET
from xml.sax.saxutils import escape, quoteattr

from hydrorisk_gis.io.qgis_styles import QGIS_VERSION


@dataclass(frozen=True)
class ProjectLayer:
    """One layer of the stored project.

    Attributes
    ----------
    table : str
        Table name in the GeoPackage (vector layer or raster table).
    title : str
        Name shown in the layer panel (with units, e.g. ``"H_R (probability per pass)"``).
    kind : {"vector", "raster"}
    qml : str
        The layer's style (a QML document from :mod:`hydrorisk_gis.io.qgis_styles`).
    geometry : {"Line", "Polygon", "Point"}, optional
        QGIS geometry type of a vector layer.
    visible : bool
        Checked in the layer tree when the project opens.
    """

    table: str
    title: str
    kind: str
    qml: str
    geometry: str | None = None
    visible: bool = True

    @property
    def layer_id(self) -> str:
        return f"{self.table}_{uuid.uuid5(uuid.NAMESPACE_URL, 'hydrorisk/' + self.table).hex}"

    def source(self, gpkg_filename: str) -> str:
        if self.kind == "vector":
            return f"./{gpkg_filename}|layername={self.table}"
        return f"GPKG:./{gpkg_filename}:{self.table}"


_WKB = {"Line": "LineString", "Polygon": "Polygon", "Point": "Point"}


def _srs_xml(crs_wkt: str, authid: str, indent: str) -> str:
    return (f"{indent}<spatialrefsys>\n"
            f"{indent}  <wkt>{escape(crs_wkt)}</wkt>\n"
            f"{indent}  <authid>{escape(authid)}</authid>\n"
            f"{indent}</spatialrefsys>\n")


def _extent_xml(tag: str, extent: tuple[float, float, float, float], indent: str) -> str:
    xmin, ymin, xmax, ymax = extent
    return (f"{indent}<{tag}>\n{indent}  <xmin>{xmin!r}</xmin>\n{indent}  <ymin>{ymin!r}</ymin>\n"
            f"{indent}  <xmax>{xmax!r}</xmax>\n{indent}  <ymax>{ymax!r}</ymax>\n{indent}</{tag}>\n")


def _style_body(qml: str) -> str:
    """The children of a QML document's ``<qgis>`` root, as XML text."""
    root = ET.fromstring(qml.split("\n", 1)[1] if qml.startswith("<!DOCTYPE") else qml)
    return "".join(ET.tostring(child, encoding="unicode") for child in root)


def project_qgs_xml(layers: list[ProjectLayer], *, gpkg_filename: str, crs_wkt: str, authid: str,
                    extent: tuple[float, float, float, float], title: str = "hydrorisk-gis risk",
                    save_time: datetime | None = None) -> str:
    """The .qgs document of a project showing *layers* (first = top of the map).

    Parameters
    ----------
    layers : list of ProjectLayer
        Layers in drawing order from top to bottom.
    gpkg_filename : str
        File name (no folder) of the GeoPackage that will hold the project; the
        layer sources are ``./<gpkg_filename>…``.
    crs_wkt, authid : str
        Project and layer CRS (WKT and e.g. ``"EPSG:26917"``).
    extent : (xmin, ymin, xmax, ymax)
        Initial map extent (CRS units).
    title : str
        Project title.
    save_time : datetime, optional
        The project's ``saveDateTime`` (default: now).
    """
    maplayers = []
    tree = []
    for layer in layers:
        attrs = ('type="vector" geometry="{g}" wkbType="{w}"'.format(g=layer.geometry, w=_WKB[layer.geometry])
                 if layer.kind == "vector" else 'type="raster"')
        provider = "ogr" if layer.kind == "vector" else "gdal"
        maplayers.append(
            f'    <maplayer {attrs} styleCategories="AllStyleCategories" hasScaleBasedVisibilityFlag="0" '
            'minScale="1e+08" maxScale="0" autoRefreshEnabled="0" autoRefreshTime="0">\n'
            f"{_extent_xml('extent', extent, '      ')}"
            f"      <id>{layer.layer_id}</id>\n"
            f"      <datasource>{escape(layer.source(gpkg_filename))}</datasource>\n"
            f"      <layername>{escape(layer.title)}</layername>\n"
            f"      <srs>\n{_srs_xml(crs_wkt, authid, '        ')}      </srs>\n"
            f'      <provider encoding="UTF-8">{provider}</provider>\n'
            '      <map-layer-style-manager current="default">\n'
            '        <map-layer-style name="default"/>\n'
            "      </map-layer-style-manager>\n"
            f"      {_style_body(layer.qml)}\n"
            "    </maplayer>\n")
        tree.append(
            f'    <layer-tree-layer id="{layer.layer_id}" name={quoteattr(layer.title)} '
            f'source={quoteattr(layer.source(gpkg_filename))} providerKey="{provider}" '
            f'checked="{"Qt::Checked" if layer.visible else "Qt::Unchecked"}" expanded="1" legend_exp="">\n'
            "      <customproperties/>\n"
            "    </layer-tree-layer>\n")
    order = "".join(f'    <layer id="{layer.layer_id}"/>\n' for layer in layers)
    now = (save_time or datetime.now(timezone.utc)).astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return (
        "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n"
        f'<qgis projectname={quoteattr(title)} version="{QGIS_VERSION}" saveDateTime="{now}">\n'
        '  <homePath path=""/>\n'
        f"  <title>{escape(title)}</title>\n"
        f"  <projectCrs>\n{_srs_xml(crs_wkt, authid, '    ')}  </projectCrs>\n"
        '  <layer-tree-group>\n    <customproperties/>\n'
        f"{''.join(tree)}"
        "  </layer-tree-group>\n"
        f"  <projectlayers>\n{''.join(maplayers)}  </projectlayers>\n"
        f"  <layerorder>\n{order}  </layerorder>\n"
        '  <mapcanvas name="theMapCanvas" annotationsVisible="1">\n'
        "    <units>meters</units>\n"
        f"{_extent_xml('extent', extent, '    ')}"
        "    <rotation>0</rotation>\n"
        f"    <destinationsrs>\n{_srs_xml(crs_wkt, authid, '      ')}    </destinationsrs>\n"
        "  </mapcanvas>\n"
        "  <properties>\n"
        '    <Paths>\n      <Absolute type="bool">false</Absolute>\n    </Paths>\n'
        "  </properties>\n"
        "</qgis>\n"
    )


def project_qgz_bytes(qgs_xml: str, *, name: str = "risk") -> bytes:
    """Zip a .qgs document into .qgz bytes (one ``<name>.qgs`` member, as QGIS's QgsProjectArchive)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        info = zipfile.ZipInfo(f"{name}.qgs", date_time=(2020, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        archive.writestr(info, qgs_xml.encode("utf-8"))
    return buffer.getvalue()


def store_project(gpkg_path: str | Path, qgz: bytes, *, project_name: str = "risk",
                  modified: datetime | None = None) -> None:
    """Insert (or replace) the project *project_name* into the GeoPackage's ``qgis_projects`` table.

    The table layout and encoding are QGIS's own (``QgsGeoPackageProjectStorage``):
    ``content`` holds the hex text of the .qgz bytes; *modified* is the
    ``last_modified_time`` recorded (default: now; the project's ``saveDateTime`` is
    *save_time* of :func:`project_qgs_xml`).
    """
    try:
        user = getpass.getuser()
    except (KeyError, OSError):  # no passwd entry (containers)
        user = "hydrorisk"
    stamp = (modified or datetime.now(timezone.utc)).astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    metadata = f'{{"last_modified_time": "{stamp}", "last_modified_user": "{user}" }}'
    with sqlite3.connect(gpkg_path) as db:
        db.execute("CREATE TABLE IF NOT EXISTS qgis_projects(name TEXT PRIMARY KEY, metadata BLOB, content BLOB)")
        db.execute("INSERT OR REPLACE INTO qgis_projects VALUES (?, ?, ?)", (project_name, metadata, qgz.hex()))
    db.close()


def read_stored_project(gpkg_path: str | Path, *, project_name: str = "risk") -> str:
    """The .qgs text of a project stored in a GeoPackage (for checks and tests)."""
    with sqlite3.connect(gpkg_path) as db:
        row = db.execute("SELECT content FROM qgis_projects WHERE name = ?", (project_name,)).fetchone()
    db.close()
    if row is None:
        raise KeyError(project_name)
    with zipfile.ZipFile(io.BytesIO(bytes.fromhex(row[0]))) as archive:
        member = next(n for n in archive.namelist() if n.endswith(".qgs"))
        return archive.read(member).decode("utf-8")
