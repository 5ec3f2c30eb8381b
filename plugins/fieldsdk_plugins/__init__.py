"""fieldsdk's built-in plugins. They register through the ``fieldsdk`` entry-point group
exactly as a third-party package does; nothing in the core imports them."""
