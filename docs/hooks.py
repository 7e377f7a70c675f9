"""MkDocs hooks: the repository's CHANGELOG.md is the site's changelog page (one file, no
copy). Its links are written for the repository (``docs/model_card.md``), so on the site,
where the page sits inside docs/, the ``docs/`` prefix is dropped."""

from pathlib import Path

from mkdocs.structure.files import File


def on_files(files, config):
    root = Path(config.config_file_path).parent
    files.append(File.generated(config, "changelog.md", abs_src_path=str(root / "CHANGELOG.md")))
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "changelog.md":
        return markdown.replace("](docs/", "](")
    return markdown
