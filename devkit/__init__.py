"""Developer tools that need the test extras (playwright): the browser launcher and the screenshot script."""
