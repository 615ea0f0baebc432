"""The commands built on the daemon and the control core: sim, demo, bench, conformance, replay, analyze, ctl, router."""
