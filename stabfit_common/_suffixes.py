"""The one list of file suffixes: which files are still images, videos and camera films.

Lower case, with the dot. Readers compare ``path.suffix.lower()`` against these, so a frame
folder, a calibration folder and a campaign folder all agree on what an image is.
"""

#: Still images by suffix, with the format name the frame reader checks their headers as:
#: frame folders, calibration image folders and campaign discovery all read this one table.
IMAGE_FORMATS = {
    ".png": "PNG",
    ".tif": "TIFF",
    ".tiff": "TIFF",
    ".jpg": "JPEG",
    ".jpeg": "JPEG",
    ".bmp": "BMP",
}

#: The suffixes of :data:`IMAGE_FORMATS`, in that order.
IMAGE_SUFFIXES = tuple(IMAGE_FORMATS)

#: Video containers read through OpenCV.
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".wmv", ".mpg", ".mpeg", ".webm")

#: A Phantom film.
PHANTOM_SUFFIXES = (".cine",)

#: A Photron film: the raw frames and either of its two header files.
PHOTRON_SUFFIXES = (".mraw", ".cih", ".cihx")

#: High-speed camera films (Phantom and Photron).
FILM_SUFFIXES = PHANTOM_SUFFIXES + PHOTRON_SUFFIXES
