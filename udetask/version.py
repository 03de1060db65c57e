"""udetask's version, in the lowest layer so that any module may name it (the derivative
cache's producer stamp, the results' ``versions``) without importing the top package."""

VERSION = "0.1.0"
__version__ = VERSION
