"""Looking at one run without a viewer: a figure (`mjspace plot`) and a video (`mjspace render`)."""
