"""`appl ui`: the browser interface for people (watch, drive, take over, give feedback, learn, deploy).

protocol: the messages a page may send and their checks; recording: segments journaled as they are recorded;
session: the live simulation and what each message does; jobs: learning and comparisons in background
processes (the learner table); server: FastAPI + WebSocket; static/index.html: the page (no build step).
"""
