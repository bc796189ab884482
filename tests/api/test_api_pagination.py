"""A page and its total are of one snapshot: a row committed by another connection while the list is
read is in both or in neither (the load bench saw a page of pending contributions with more items than
its total, 11, on PostgreSQL, whose read committed gives each statement its own snapshot, when count
and page were two statements)."""

from __future__ import annotations

from sqlalchemy import event, text

from app.db.session import make_engine


def test_a_row_committed_while_a_list_is_read_is_in_its_page_and_total_alike(client, engine, db_url):
    for k in range(3):
        assert client.post("/v1/sites", json={"name": f"site {k}"}).status_code == 201
    other = make_engine(db_url)
    added = []

    def commit_one_more(conn, cursor, statement, parameters, context, executemany):
        # right after the list's first statement on sites, another client adds a site
        if not added and "FROM sites" in statement and statement.lstrip().upper().startswith("SELECT"):
            added.append(True)
            with other.begin() as c:
                c.execute(
                    text(
                        "INSERT INTO sites (name, description, created_at, map_joining) "
                        "VALUES ('late', '', CURRENT_TIMESTAMP, 'automatic')"
                    )
                )

    event.listen(engine, "after_cursor_execute", commit_one_more)
    try:
        page = client.get("/v1/sites").json()
    finally:
        event.remove(engine, "after_cursor_execute", commit_one_more)
        other.dispose()
    assert added
    assert page["total"] == len(page["items"]), page
    assert client.get("/v1/sites").json()["total"] == 4
