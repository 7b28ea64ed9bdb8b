"""The operator's console: ``sgdt serve``, a web page beside the CLI at the top of the data
flow. It runs one ``plan_and_execute`` episode at a time with the closed loop
(:mod:`sgdt.monitor.watch`), streams its frames, plan and replans to every watching tab, takes
guidance (compiled by :mod:`sgdt.planner.compile`, shown back, applied once confirmed) and the
operator's pause, resume, stop and demonstration disturbances.

    episode   the episode thread: the pipeline's observer, the operator's controls
    hub       fan-out to the tabs, never blocking the episode
    app       the Starlette application: routes, token, limits, the stream
    serve     uvicorn on a bound socket, the token printed at start
    page/     the one page (HTML, CSS, JavaScript; no build step)
"""
