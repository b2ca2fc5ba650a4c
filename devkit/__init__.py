"""Developer tools, outside the product: the browser launcher and the screenshot script (they need the test
extras, playwright), and seeded original-format KGN checkpoints for tests and golden data."""
