"""``python -m fieldsdk``: the ``fieldsdk`` command line."""

from fieldsdk.cli import main

if __name__ == "__main__":
    main()
