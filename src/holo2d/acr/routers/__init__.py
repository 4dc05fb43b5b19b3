"""The ACR app's routes, one router per area: operator pages, exports, subject pages."""
