"""The operator's annotation page (``wrinkleproc annotate CUSTOMER_DIR``, docs/annotate.md).

A local web page for one customer folder: place the landmarks on the photo and on scan
views the operator turns by dragging (or let the detector place them), draw the wrinkle
strokes or accept suggested ones, see while working whether the landmarks align and
whether each wrinkle will show in print, save ``landmarks.json`` and ``strokes.json`` and
mark the folder ``READY``.  The page (``wrinkleproc/web/``) is static plain JavaScript;
this package is its server:

- :mod:`~wrinkleproc.annotate.view`: the scan views' camera maths (pure);
- :mod:`~wrinkleproc.annotate.live`: the live checks (alignment residuals, print preview);
- :mod:`~wrinkleproc.annotate.session`: :class:`Annotator`, the folder operations;
- :mod:`~wrinkleproc.annotate.server`: HTTP on 127.0.0.1, what it refuses;
- :mod:`~wrinkleproc.annotate.cli`: the command.

==============================  ==================================================================
``GET  /``                       the page (``/app.js``, ``/style.css``)
``GET  /api/state``              folder, photo size, saved landmarks/strokes, suggestions, presets
``GET  /api/photo``              the photo's bytes
``GET  /api/scan/cloud``         surface points + normals drawn while a view is turned
``POST /api/scan/view``          ``{"view": {...}}`` -> PNG (base64) of the scan, its camera and orbit
``POST /api/scan/pick``          ``{"view": {...}, "x", "y"}`` -> the 3D surface point under a pixel
``POST /api/check``              ``{"landmarks", "strokes", "suggested"}`` -> residual per landmark, strokes on the scan
``POST /api/print-preview``      ``{"strokes", "landmarks"}`` -> printed depth/width, shows or not
``POST /api/suggest``            ``{"landmarks"}`` -> suggested strokes (``wrinkleproc suggest``)
``POST /api/landmarks/auto``     automatic landmarks on the photo and the scan
``POST /api/save``               ``{"files": {"landmarks.json": ..., "strokes.json": ...}}``
``POST /api/ready``              full ``check_folder`` + alignment; on success writes ``READY``
``POST /api/preview``            alignment + stroke projection (``alignment.align_customer``)
``GET  /api/preview/overlay.png``  the preview's overlay image
==============================  ==================================================================
"""

from wrinkleproc.annotate.cli import add_arguments, run
from wrinkleproc.annotate.server import MAX_BODY, AnnotateServer, Handler, serve
from wrinkleproc.annotate.session import EDITABLE, Annotator, Refused, SaveResult, annotate_config

__all__ = ["EDITABLE", "MAX_BODY", "AnnotateServer", "Annotator", "Handler", "Refused", "SaveResult",
           "add_arguments", "annotate_config", "run", "serve"]
