# Convenience aliases; ./run is the real entry point (works where make is not installed).
.PHONY: demo test setup lint
demo: ; ./run demo
test: ; ./run test
setup: ; ./run setup
lint: ; ./run lint
