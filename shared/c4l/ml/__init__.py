"""The ML core: works on tensors, images and plain records; imports no web, queue or database code."""
