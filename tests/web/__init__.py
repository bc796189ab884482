"""The browser pages and the SVG/PNG map drawing, through the real app without a browser."""
