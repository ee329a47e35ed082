"""The RendAsunder gateway: the one door users come through.

Browsers hold live sessions over the WebSocket at /ws (binary protobuf, session.proto); scripts use
REST under /api/v1 (snapshots, datasets, transfer-function presets, flight paths, offline
renders). Behind it, one render cluster coordinator over ZeroMQ (render.proto).
"""
