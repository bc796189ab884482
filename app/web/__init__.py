"""The browser view: server-rendered pages at ``/`` and ``/v1/maps/{id}/render.svg|png``.

Modules: ``pages`` (routes of the HTML pages), ``render`` (the image endpoints), ``views`` and
``html`` (HTML builders), ``svg_map`` and ``png`` (the hexagon map drawn as SVG / PNG), ``plots``
(SVG line plots), ``colours`` (shading scales), ``data`` (what the pages read through the services).
Dependency direction: app.web -> app.api (request dependencies) -> app.services -> app.db; the app
factory (app/main.py) includes the routers.
"""
