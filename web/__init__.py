"""The browser pages and their ES modules, CSS and images, shipped as package data.

three.js is not committed: the build copies it from node_modules/three into web/vendor/
(setup.py), and a checkout serves it from node_modules/ directly (server/routes/pages.py).
"""
